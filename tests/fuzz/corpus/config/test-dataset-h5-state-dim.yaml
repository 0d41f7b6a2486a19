scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset:
    path: a-{id}.h5
    gamma: 0.9
algorithm: {iterations: 5}
