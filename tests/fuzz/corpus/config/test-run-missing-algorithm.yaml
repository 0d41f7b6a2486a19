algorithm:
  runs:
    - algorithm: gtd2
      mu_theta: 3.75e-7
      mu_omega: 5e-7
    - name: mystery
      mu_theta: 1e-7
      mu_omega: 1e-7
