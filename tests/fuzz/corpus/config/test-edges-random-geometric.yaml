# An edge list only makes sense for an explicit topology.
swarm:
  agents: 3
topology:
  kind: random_geometric
  radius: 0.5
  edges:
    - [0, 1]
    - [1, 2]
