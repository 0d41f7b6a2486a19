# Valid but unusual spellings (used by the unit tests).
swarm:
  agents: +12
  seed: 0xFF
  run_id: a.b-c_1
topology:
scenario:
  samples: 2e1
  auv:
    gamma: .95
algorithm:
  epochs: 1e3
  minibatch: 5
  eta: 1E-3
  U: C
  theta_prior: [1, -2.5, 3e-1]
  q: 0.25
  init: random
  init_scale: 2
  runs:
    - algorithm: alg2
      mu_theta: 1e-7
      mu_omega: 2e-7
output:
  dir: out
  export: no
  plot: False
  progress: off
dds:
  domain: 232
  profiles: /etc/fdpe/profiles.xml
  participant_profile: p
  start_timeout_s: 1.5
  iteration_timeout_s: 2
  end_timeout_s: 3
  log_interval_s: 0.5
  liveliness_lease_s: 4
  heartbeat_ms: 50
  datagen_linger_s: 6
