swarm:
  agents: 4
---
swarm:
  agents: 5
