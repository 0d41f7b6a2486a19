# A misspelt section name.
swarm:
  agents: 4
algoritm:
  epochs: 10
