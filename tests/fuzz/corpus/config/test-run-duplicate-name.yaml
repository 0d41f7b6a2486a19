algorithm:
  runs:
    - name: fd
      algorithm: fast_diffusion
      mu_theta: 1.5e-7
      mu_omega: 2e-7
    - algorithm: gtd2
      mu_theta: 3.75e-7
      mu_omega: 5e-7
    - name: fd
      algorithm: fast_diffusion
      mu_theta: 1e-7
      mu_omega: 1e-7
