# A valid explicit ring with explicit weights (used by the unit tests).
swarm:
  agents: 6
  run_id: ring-weights
topology:
  kind: explicit
  edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0]]
  weights: [0.25, 0.25, 0.25, 0.25, 0.25, 0.25]
  rule: averaging   # ignored: explicit weights are symmetric
scenario:
  samples: 20
