topology:
  radius: 0.3
  weights: [0.5]
