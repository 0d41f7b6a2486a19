# FDPE preset "mdp-regions": the paper's claim that a network learns where no agent can learn
# alone (sections II-III: "the agents can divide the entire state space in sections"), off-policy
# for real. A ring of 60 states cut into 6 regions; each of the 12 agents records short episodes
# that start in its own region, under its own behaviour policy, and sees about 17 states (4 of
# the 12 feature tiles). Alone, its problem is singular; together, the network's is not.
#
#   fdpe-sim --config config/mdp-regions.yaml      the network, the baselines, and each agent alone:
#                                                  figure1.png, alone.png, alone.csv (seconds)
#   fdpe-swarm up config/mdp-regions.yaml          the same network as a DDS swarm of 12 agents
#
# The scenario is documented in docs/algorithm.md ("The finite-MDP scenario"); fields not written
# here take their defaults (docs/config.md). Unknown keys are errors.

swarm:
  agents: 12              # K; two agents per region
  seed: 2019              # master seed: the MDP, the policies, every agent's data and orders
  run_id: mdp-regions     # names the run in logs, results and DDS messages

topology:
  kind: random_geometric  # K random points in the unit square, linked when closer than radius
  radius: 0.45            # connects 12 points (23 edges with this seed)
  rule: metropolis        # symmetric, doubly stochastic weights

scenario:
  kind: finite_mdp        # a ring world with known transition probabilities
  samples: 2000           # N per agent: 400 episodes of episode_length steps
  mdp:
    states: 60            # S states on a ring; actions: one step counter-clockwise (0) or clockwise (1)
    features: 12          # M tiles of 5 neighbouring states (feature_kind: tiles)
    feature_kind: tiles   # tiles (x_s = e_{floor(s M / S)}) or random (seeded Gaussian features)
    slip: 0.1             # an action moves the other way with this probability
    gamma: 0.9            # discount
    regions: 6            # arcs of 10 states; agent k starts its episodes in region k mod 6
    episode_length: 5     # steps per episode: short, so an agent stays near its region
    target_min: 0.25      # target policy pi(clockwise | s) ~ U(0.25, 0.75) per state
    target_max: 0.75
    behaviour_min: 0.1    # agent k's behaviour phi_k(clockwise | s) ~ U(0.1, 0.9) per state and agent:
    behaviour_max: 0.9    # both actions keep a positive probability, xi = pi / phi_k in [0.28, 7.5]
    reward_scale: 1.0     # R(s') ~ U(-1, 1) per state

algorithm:
  epochs: 100             # passes over each agent's data (Fast Diffusion is at 1e-18 by epoch 50)
  minibatch: 2            # B; J = N / B = 1000 iterations per epoch
  eta: 1.0e-4             # regularisation weight
  U: identity
  q: auto                 # 1/K
  runs:
    - name: fast_diffusion
      algorithm: fast_diffusion
      mu_theta: 10.0      # q * mu = 0.83: tile features have a per-sample curvature of about xi <= 7.5
      mu_omega: 10.0
    - name: gtd2
      algorithm: gtd2     # the paper's ratio of the GTD2 steps (3.75 : 5) and decay
      mu_theta: 7.5
      mu_omega: 10.0
      decay: 0.06
    - name: alg2
      algorithm: alg2
      mu_theta: 10.0
      mu_omega: 10.0
      decay: 0.06

output:
  dir: results/mdp-regions  # results folder (relative to the working directory)
  alone: true             # also run each agent alone on its own data: alone.csv, alone.png

dds:                      # used by the DDS swarm only
  domain: 0               # DDS domain id, 0..232 (tests pick their own)
  profiles: dds/fdpe-profiles.xml  # Fast DDS XML profiles, relative to this file's folder
