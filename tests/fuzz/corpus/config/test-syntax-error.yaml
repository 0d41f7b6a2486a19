# An unclosed flow sequence.
swarm:
  agents: 4
topology:
  kind: explicit
  edges: [[0, 1], [1, 2], [2, 3]
  rule: metropolis
