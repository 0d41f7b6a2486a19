scenario:
  kind: dataset
  features: {kind: one_hot, states: 2}
  dataset:
    path: a-{id}.csv
    state: [s]
    action: [a]
    next_state: [s2]
    gamma: 0.9
    target_policy: {kind: tabular, probabilities: [[0.5, 0.5], [0.7, 0.2]]}
algorithm: {iterations: 5}
