scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset: {path: "a-{id}.csv", state: [y, z], next_state: [y2, z2], gamma: 0.9}
algorithm:
  minibatch: 2
