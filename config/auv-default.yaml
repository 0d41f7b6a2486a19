# FDPE preset "auv-default": the paper's AUV heading scenario (section IV) with step sizes
# that converge.
#
# This file drives every front end:
#   fdpe-sim     --config config/auv-default.yaml           all agents in one process
#   fdpe-datagen --config config/auv-default.yaml           publishes each agent's dataset over DDS
#   fdpe-agent   --config config/auv-default.yaml --id K    agent K (0-based) of the DDS swarm
#   fdpe-swarm   up config/auv-default.yaml                 starts the data generator and every agent
# It is also compiled into the binaries as the built-in default, used when no --config is given.
#
# Every field is optional. An omitted field takes its default from docs/config.md; the values
# written here equal those defaults except where a comment says "if omitted: ...". Unknown keys
# are errors, so a misspelt key never falls back to a default silently. Numbers may be written as
# 0.0001 or 1e-4.

swarm:
  agents: 100             # K: number of agents (nodes of the network); integer >= 1; if omitted: 10
  seed: 2019              # master seed; the topology, every agent's data, minibatch orders and initial
                          # points are drawn from streams derived from (seed, agent, purpose), so a
                          # simulation and a DDS swarm with the same seed see identical numbers.
  run_id: auv-default     # names the run in logs, result files and DDS messages; letters, digits, _ . -
                          # (if omitted: fdpe)

topology:
  kind: random_geometric  # K points uniform in the unit square, linked when closer than `radius`;
                          # redrawn until the graph is connected. (The alternative, `explicit`,
                          # takes an edge list: see config/explicit-ring.yaml.)
  radius: 0.2             # connection radius in unit-square units; > 0
  max_attempts: 10000     # draws tried before giving up on a connected graph; integer >= 1
  rule: metropolis        # combination weights l_kn over the links:
                          # (d_k = number of neighbours of agent k)
                          #   metropolis  1/(1 + max(d_k, d_n))     symmetric, doubly stochastic
                          #   laplacian   1/(1 + max degree)        symmetric, doubly stochastic
                          #   max_degree  1/K                       symmetric, doubly stochastic
                          #   averaging   1/(1 + d_k) at agent k    NOT symmetric: refused with fast_diffusion

scenario:
  kind: auv_lqr           # one heading axis of an AUV under a noisy PD controller; finite_mdp is the
                          # other scenario (config/mdp-regions.yaml, docs/config.md "scenario.mdp")
  samples: 60             # N: transitions recorded by each agent; integer >= 1
  importance: on_policy   # importance weights xi: on_policy sets xi = 1 (the documented choice here);
                          # exact uses the Gaussian likelihood ratio, which is degenerate for this plant
  ess_warn_fraction: 0.1  # exact mode only: warn when an agent's effective sample size < fraction * N;
                          # in (0, 1]
  auv:                    # plant, cost and behaviour-policy constants; all are the paper's values
    T: 0.1                # sampling period [s]; > 0
    N_r: -0.23            # linear yaw drag coefficient
    I_z: 1.41             # yaw moment of inertia; I_z - N_rdot must be > 0
    N_rdot: -0.56         # added-mass (yaw) coefficient
    q_heading: 1.0        # state cost Q = diag(q_heading, 0) on the heading error; >= 0
    r_action: 0.01        # action cost R on the rudder command; > 0
    gamma: 0.99           # discount factor; in (0, 1)
    y_d: 0.0              # desired heading [deg]
    gain_sigma: 0.1       # std of each agent's behaviour gains p_k, d_k around the LQR gains; >= 0
    noise_sigma: 0.05     # std of the heading and yaw-rate observation noises n_y, n_z; > 0
    heading_range_deg: 180.0  # initial heading y_0 ~ U(-range, range) degrees; > 0

algorithm:
  epochs: 2000            # passes over each agent's data; integer >= 1
  minibatch: 2            # B: transitions per iteration; integer >= 1, must divide scenario.samples.
                          # An epoch is J = N / B iterations, i.e. J exchanges with the neighbours.
  eta: 1.0e-4             # regularisation weight eta of (eta/2)||theta - theta_prior||^2_U; > 0
  U: identity             # regulariser metric U: identity (I) or C (the feature covariance)
  # theta_prior: [0, 0, 0]  # prior for theta, one entry per feature; omitted = zeros
  q: auto                 # per-agent step scaling q_k; auto = 1/K, or a number > 0
  init: zeros             # initial iterate psi = [theta; omega]: zeros or random (normal)
  init_scale: 1.0         # std of the random initial point (init: random only); > 0
  divergence_norm: 1.0e8  # a run whose max |psi| exceeds this at an epoch end is reported diverged; > 0
  divergence_growth: 1.0e4  # a run whose mean squared empirical error grows past this many times its
                          # epoch-0 value is reported diverged too, even below divergence_norm; > 1
  runs:                   # the algorithms compared, each on the same data, graph and minibatch order.
                          # Steps decay per epoch e as mu(e) = mu / (1 + decay * e).
    - name: fast_diffusion        # display name, unique (default: the algorithm)
      algorithm: fast_diffusion   # Algorithm 1 of the paper: exact diffusion with amortised variance reduction
      mu_theta: 1.5e-7            # step size of the value parameters theta; > 0
      mu_omega: 2.0e-7            # step size of the dual variable omega; > 0
      decay: 0                    # >= 0; 0 = constant steps
    - name: gtd2
      algorithm: gtd2             # diffusion GTD2 (Macua et al. 2015), the paper's steps
      mu_theta: 3.75e-7
      mu_omega: 5.0e-7
      decay: 0.06
    - name: alg2
      algorithm: alg2             # ALG2 (Stankovic & Stankovic 2016), the paper's steps
      mu_theta: 5.0e-7
      mu_omega: 5.0e-7
      decay: 0.06

output:
  dir: results/auv-default  # results folder, created if missing (relative to the working directory;
                            # if omitted: results)
  export: true            # also write each agent's dataset and the combination matrix
  plot: true              # draw figure1.png with gnuplot
  progress: true          # show a progress display on the terminal
  alone: false            # fdpe-sim: also run each agent alone on its own data (alone.csv, alone.png)

dds:                      # used by fdpe-agent, fdpe-datagen and fdpe-swarm; ignored by fdpe-sim
  domain: 0               # DDS domain id; integer 0..232
  profiles: dds/fdpe-profiles.xml  # Fast DDS XML profiles; a relative path is relative to THIS file's
                          # folder. Empty or omitted = $FASTRTPS_DEFAULT_PROFILES_FILE, else Fast DDS's built-in QoS.
  participant_profile: fdpe_participant  # participant profile name inside the XML file
  start_timeout_s: 120    # start barrier: neighbours matched and data received within this [s]; > 0
  iteration_timeout_s: 30 # longest wait for one iteration's neighbour vectors [s]; > 0
  end_timeout_s: 30       # end barrier: wait for acknowledgement of the last vector [s]; > 0
  log_interval_s: 2       # how often a waiting agent logs what it is waiting for [s]; > 0
  liveliness_lease_s: 5   # a neighbour silent this long is reported lost [s]; > 0
  heartbeat_ms: 20        # reliable writer heartbeat period [ms]; integer >= 1 (tens of ms repair
                          # losses quickly; the Fast DDS default is 3 s)
  combine_protocol: reliable  # reliable (RELIABLE DDS repairs losses) or lockstep (best-effort
                          # vectors, re-sent by the protocol itself; docs/dds.md); one per swarm
  datagen_linger_s: 120   # the data generator waits this long for the next agent to confirm its data [s]; > 0
  interfaces: loopback    # built-in transport (no profiles): loopback (this host only) or all (hosts, containers)
  discovery_servers: []   # Fast DDS Discovery Servers ("IPv4:port", entry i = server id i); [] = multicast discovery
  announce_period_s: 2    # participant announcements after the initial burst [s]; > 0
  # security: /etc/fdpe/security   # DDS-Security: a folder from `fdpe-swarm certs`, or off; omitted = this host only
  # peers: [192.168.10.11]          # unicast discovery to these hosts (needed by security off the host)
