algorithm:
  epochs: 2.5
