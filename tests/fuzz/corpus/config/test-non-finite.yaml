algorithm:
  divergence_norm: .inf
