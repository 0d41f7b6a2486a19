algorithm:
  runs:
    - algorithm: alg2
      mu_theta: 5e-7
