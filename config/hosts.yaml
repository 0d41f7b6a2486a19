# FDPE preset "hosts": config/small.yaml (10 agents) for swarms across hosts and lossy links:
# DDS on every interface, the lossy-link settings of docs/networks.md, 60 epochs per run.
#
#   sudo fdpe-swarm up config/hosts.yaml --hosts 10 --loss 20   # 10 emulated hosts, 20% UDP loss
#
# On real robots: the same file on every robot, one fdpe-agent --id K each (docs/operations.md).

swarm:
  agents: 10              # K: number of agents; integer >= 1
  seed: 2019              # master seed of every random stream (topology, data, orders, initial point)
  run_id: hosts           # names the run in logs, results and DDS messages; letters, digits, _ . -

topology:
  kind: random_geometric  # K random points in the unit square, linked when closer than radius
  radius: 0.5             # larger than the paper's 0.2 so that 10 points connect quickly; > 0
  rule: metropolis        # symmetric, doubly stochastic weights 1/(1 + max(d_k, d_n))

scenario:
  kind: auv_lqr           # AUV heading control under a noisy PD controller (paper section IV)
  samples: 60             # N: transitions per agent; must be a multiple of algorithm.minibatch
  importance: on_policy   # xi = 1 (the exact likelihood ratio is degenerate for this plant)

algorithm:
  epochs: 60              # passes over the data (1800 rounds per run: minutes at 20% loss)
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
  dir: results/hosts      # results folder, created if missing (relative to the working directory)

dds:                      # used by the DDS swarm only
  domain: 0               # DDS domain id, 0..232 (tests pick their own)
  profiles: dds/fdpe-profiles.xml  # Fast DDS XML profiles, relative to this file's folder
  participant_profile: fdpe_participant_lan  # every interface: the hosts' eth0, not only loopback
  # Traffic leaves each host, so a security decision is required (docs/security.md). off suits
  # fdpe-swarm up --hosts, whose hosts are namespaces of this machine; on robots, run
  # `fdpe-swarm certs hosts.yaml DIR` and set security: DIR.
  security: off
  # Lossy links (docs/networks.md): repair a lost combine vector within a few ms, and announce
  # participants every second so that a peer whose first announcements were lost is found soon.
  heartbeat_ms: 5
  announce_period_s: 1
