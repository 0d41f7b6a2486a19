# Two gtd2 runs without names would both be called "gtd2".
algorithm:
  runs:
    - algorithm: gtd2
      mu_theta: 3.75e-7
      mu_omega: 5e-7
      decay: 0.06
    - algorithm: gtd2
      mu_theta: 3.75e-7
      mu_omega: 5e-7
