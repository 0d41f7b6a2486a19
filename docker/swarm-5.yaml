# Five agents on a ring, for docker/compose.yaml. Same scenario as config/small.yaml.
swarm:
  agents: 5
  seed: 2019
  run_id: compose-5
topology:
  kind: explicit
  edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]]
  rule: metropolis
scenario:
  kind: auv_lqr
  samples: 60
algorithm:
  epochs: 300
  minibatch: 2
  q: 0.01
  runs:
    - {name: fast_diffusion, algorithm: fast_diffusion, mu_theta: 6.0e-7, mu_omega: 2.0e-7}
output:
  dir: results/compose-5
dds:
  domain: 0
  profiles: /etc/fdpe/dds/fdpe-profiles.xml
  participant_profile: fdpe_participant_lan  # containers talk over the bridge, not loopback
  security: off  # a decision is required off the host (docs/security.md); a demo on one machine's bridge
