algorithm:
  tolerance: 1.0e-6
