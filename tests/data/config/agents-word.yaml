swarm:
  agents: ten
