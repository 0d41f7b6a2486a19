swarm:
  agents: 4
topology:
  kind: explicit
  edges: [[0, 1], [1, 2], [2, 3], [3, 0]]
  weights: [0.25, 0.25, 0.25]
