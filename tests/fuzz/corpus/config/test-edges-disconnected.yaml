# Two separate pairs: 0-1 and 2-3.
swarm:
  agents: 4
topology:
  kind: explicit
  edges:
    - [0, 1]
    - [2, 3]
