algorithm:
  divergence_growth: 1
