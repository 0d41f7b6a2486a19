# FDPE preset "small": a small, fast network for tests, the swarm demo and quick experiments. The
# paper's scenario with 10 agents, 60 transitions each and 1000 epochs; q and mu_theta are tuned
# for 10 agents (Fast Diffusion reaches a squared empirical error near 1e-13).
#
#   fdpe-sim --config config/small.yaml                  all agents in one process (seconds)
#   fdpe-swarm up config/small.yaml                      the same run as a DDS swarm of 10 agents
#   fdpe-agent --config config/small.yaml --id K         agent K (0..9); fdpe-datagen likewise
#
# Fields not written here take their defaults (docs/config.md); config/auv-default.yaml lists and
# explains every field. Unknown keys are errors.

swarm:
  agents: 10              # K: number of agents; integer >= 1
  seed: 2019              # master seed of every random stream (topology, data, orders, initial point)
  run_id: small           # names the run in logs, results and DDS messages; letters, digits, _ . -

topology:
  kind: random_geometric  # K random points in the unit square, linked when closer than radius
  radius: 0.5             # larger than the paper's 0.2 so that 10 points connect quickly; > 0
  rule: metropolis        # symmetric, doubly stochastic weights 1/(1 + max(d_k, d_n))

scenario:
  kind: auv_lqr           # AUV heading control under a noisy PD controller (paper section IV)
  samples: 60             # N: transitions per agent; must be a multiple of algorithm.minibatch
  importance: on_policy   # xi = 1 (the exact likelihood ratio is degenerate for this plant)

algorithm:
  epochs: 1000            # passes over the data; integer >= 1
  minibatch: 2            # B: transitions per iteration; J = N / B = 30 iterations per epoch
  eta: 1.0e-4             # regularisation weight; > 0
  U: identity             # regulariser metric: identity or C
  q: 0.015               # per-agent step scaling q_k (auto = 1/K = 0.1 would diverge: with only
                          # 10 agents, q*mu*max sample curvature (~1e9 at a 180-degree heading) must stay small)
  runs:                   # mu(e) = mu / (1 + decay * e) at epoch e
    - name: fast_diffusion
      algorithm: fast_diffusion   # the paper's Algorithm 1
      mu_theta: 6.0e-7            # theta step; > 0 (4x the K=100 preset: the theta block is the slow one)
      mu_omega: 2.0e-7            # omega step; > 0
      decay: 0                    # constant steps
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
  dir: results/small      # results folder, created if missing (relative to the working directory)

dds:                      # used by the DDS swarm only
  domain: 0               # DDS domain id, 0..232 (tests pick their own)
  profiles: dds/fdpe-profiles.xml  # Fast DDS XML profiles, relative to this file's folder
