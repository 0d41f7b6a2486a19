# A star around agent 0: its edge weights add up to 1.25, leaving a negative self weight.
swarm:
  agents: 4
topology:
  kind: explicit
  edges: [[0, 1], [0, 2], [0, 3]]
  weights: [0.5, 0.5, 0.25]
