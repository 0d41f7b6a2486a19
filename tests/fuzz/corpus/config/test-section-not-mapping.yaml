swarm: 10
