algorithm:
  epochs: 10
  eta: abc
