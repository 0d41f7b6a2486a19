# A negative step size. The offending value is on line 14.
swarm:
  agents: 4
  seed: 7
  run_id: negative-step

scenario:
  samples: 20

algorithm:
  epochs: 10
  runs:
    - algorithm: fast_diffusion
      mu_theta: -1e-7
      mu_omega: 2e-7
