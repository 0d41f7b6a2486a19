scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset:
    path: a-{id}.csv
    state: [y]
    action: [a]
    next_state: [y2]
    gamma: 0.9
    actions: continuous
    target_policy: {kind: linear_gaussian, gain: [[1.0]], offset: [0.0], covariance: [[0.0]]}
algorithm: {iterations: 5}
