swarm:
  agents: 3
topology:
  kind: explicit
  edges:
    - [0, 1, 2]
