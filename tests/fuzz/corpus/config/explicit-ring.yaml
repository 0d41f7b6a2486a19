# FDPE example "explicit-ring": an explicit topology. Six agents in a ring, 0-1-2-3-4-5-0, instead
# of a random geometric graph. Use this form to reproduce a physical network (which vehicle can hear
# which) or to study a particular graph.
#
#   fdpe-sim --config config/explicit-ring.yaml           all six agents in one process
#   fdpe-swarm up config/explicit-ring.yaml               the same run as a DDS swarm
#   fdpe-agent --config config/explicit-ring.yaml --id K  agent K (0..5); fdpe-datagen likewise
#
# Fields not written here take their defaults (docs/config.md); config/auv-default.yaml lists and
# explains every field. Unknown keys are errors.

swarm:
  agents: 6               # K: the agent ids in the edge list below run from 0 to K-1
  seed: 2019              # master seed (data, minibatch orders, initial points)
  run_id: explicit-ring   # names the run in logs, results and DDS messages

topology:
  kind: explicit          # the graph is exactly the edge list below (radius/max_attempts unused)
  edges:                  # undirected links [a, b]: a and b exchange vectors every iteration.
    - [0, 1]              # Each id is in 0..K-1, a != b, and each pair appears once ([1, 0]
    - [1, 2]              # repeats [0, 1]). The edges must connect every agent.
    - [2, 3]
    - [3, 4]
    - [4, 5]
    - [5, 0]
  rule: metropolis        # weights derived from the graph: each agent has degree 2, so every link
                          # gets 1/(1 + max(2, 2)) = 1/3 and every self weight is 1 - 2/3 = 1/3.
  # Alternatively, give one weight per edge, in the order of `edges`, each in (0, 1); `rule` is
  # then ignored and each agent's self weight is 1 minus the sum of its edges' weights (so the
  # weights at each agent must sum to at most 1). Uncomment to give every link 0.25, leaving each
  # agent a self weight of 0.5:
  # weights: [0.25, 0.25, 0.25, 0.25, 0.25, 0.25]

scenario:
  kind: auv_lqr           # AUV heading control under a noisy PD controller (paper section IV)
  samples: 60             # N: transitions per agent; a multiple of algorithm.minibatch

algorithm:
  epochs: 1000            # passes over the data
  minibatch: 2            # B: J = N / B = 30 iterations (neighbour exchanges) per epoch
  q: 0.015                # per-agent step scaling; auto (1/K) diverges with so few agents
  runs:                   # mu(e) = mu / (1 + decay * e) at epoch e
    - name: fast_diffusion
      algorithm: fast_diffusion   # the paper's Algorithm 1 (needs symmetric weights, as here)
      mu_theta: 6.0e-7            # theta step; > 0
      mu_omega: 2.0e-7            # omega step; > 0
    - name: gtd2
      algorithm: gtd2             # diffusion GTD2 baseline, the paper's steps
      mu_theta: 3.75e-7
      mu_omega: 5.0e-7
      decay: 0.06
    - name: alg2
      algorithm: alg2             # ALG2 baseline, the paper's steps
      mu_theta: 5.0e-7
      mu_omega: 5.0e-7
      decay: 0.06

output:
  dir: results/explicit-ring  # results folder, created if missing

dds:                      # used by the DDS swarm only
  domain: 0               # DDS domain id, 0..232
  profiles: dds/fdpe-profiles.xml  # Fast DDS XML profiles, relative to this file's folder
