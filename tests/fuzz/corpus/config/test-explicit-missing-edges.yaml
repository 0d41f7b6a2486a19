swarm:
  agents: 3

topology:
  kind: explicit
  rule: metropolis
