swarm:
  agents: 4
  seed: 1
  agents: 5
