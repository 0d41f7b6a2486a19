# A misspelt key inside a run.
algorithm:
  runs:
    - algorithm: fast_diffusion
      mu_theta: 1.5e-7
      mu_thta: 2.0e-7
