swarm:
  agents: 4
topology:
  kind: explicit
  edges: [[0, 1], [2, 2], [2, 3]]
