scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset:
    path: a-{id}.h5
    state_dim: 2
    reward: r
    gamma: 0.9
algorithm: {iterations: 5}
