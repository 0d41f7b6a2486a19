swarm:
  agents: 3
topology:
  kind: explicit
  edges: [[0, 1], [1, 2]]
  weights:
    - 0.25
    - 1.5
