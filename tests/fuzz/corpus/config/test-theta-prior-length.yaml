algorithm:
  theta_prior: [-7.0, -1.4]
