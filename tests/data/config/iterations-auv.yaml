algorithm:
  iterations: 30
