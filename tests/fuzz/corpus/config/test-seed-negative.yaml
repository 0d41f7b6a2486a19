swarm:
  seed: -1
