#pragma once
// FDPE configuration: one YAML file drives both the simulator (fdpe-sim) and the DDS swarm
// (fdpe-agent, fdpe-datagen, fdpe-swarm). This header holds plain structs with their defaults;
// the loader is the only code in FDPE that sees YAML. Field reference: docs/config.md.
#include <algorithm>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/features.hpp"
#include "fdpe/core/finite_mdp.hpp"
#include "fdpe/core/importance.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/core/problem.hpp"
#include "fdpe/core/topology.hpp"

namespace fdpe::config {

/// A configuration error. what() is one line: "<file>:<line>: <field.path> <problem> (got <value>)".
class ConfigError : public core::Error {  // bad input: exit code 2 (runtime::exit_code_of)
 public:
  using core::Error::Error;
};

struct SwarmConfig {
  int agents = 10;                ///< K >= 1
  std::uint64_t seed = 2019;      ///< master seed of every random stream
  std::string run_id = "fdpe";    ///< names the run in logs, results and DDS messages
};

struct TopologyConfig {
  std::string kind = "random_geometric";  ///< random_geometric | explicit
  double radius = 0.2;                    ///< random_geometric: connection radius, > 0
  int max_attempts = 10000;               ///< random_geometric: redraws before giving up, >= 1
  std::optional<std::uint64_t> seed;      ///< random_geometric: graph seed; absent = swarm.seed
  core::CombinationRule rule = core::CombinationRule::kMetropolis;  ///< used unless weights are given
  std::vector<std::pair<int, int>> edges; ///< explicit: undirected edges [a, b]
  std::vector<double> weights;            ///< explicit, optional: one weight per edge (else `rule`)
};

enum class ScenarioKind { kAuvLqr, kFiniteMdp, kDataset };
std::string to_string(ScenarioKind k);  ///< "auv_lqr" | "finite_mdp" | "dataset"

/// scenario.dataset (kind: dataset; docs/datasets.md): each agent's logged transitions, read from
/// a file on its own host. Column names are CSV header names; HDF5 files have the Minari episode
/// layout, where the probability names are datasets under infos/.
struct DatasetConfig {
  /// The file, "{id}" replaced by the agent id (as agent.state_dir); relative to the config's
  /// folder. Without "{id}" it is a fleet file: every agent reads it and takes the rows whose
  /// agent_column names it. Not part of the fingerprint: each agent's data enters its checkpoint
  /// through a digest instead.
  std::string path;
  enum class Format { kCsv, kHdf5 };
  Format format = Format::kCsv;  ///< from `format`, else the extension (.csv; .h5, .hdf5)
  /// CSV: the column with each row's agent id. Required for a fleet file; optional in a per-agent
  /// file (each row must then name this agent).
  std::string agent_column;
  std::vector<std::string> state, action, next_state;  ///< CSV columns of s, a, s'
  std::string reward = "reward";
  std::string terminal;   ///< CSV column (HDF5: terminations); empty = no terminal transitions
  std::string truncated;  ///< CSV column (HDF5: truncations); empty = none
  int state_dim = 0;      ///< the state's dimension (CSV: the state columns; HDF5: required)
  int action_dim = 0;     ///< the action's dimension (CSV: the action columns; HDF5: required)
  /// Where the importance weights xi = pi(a|s) / mu(a|s) come from: behaviour_prob and
  /// target_prob columns (or behaviour_prob and target_policy), a log_ratio column, a xi column,
  /// or none (on_policy: xi = 1).
  core::WeightSource weights = core::WeightSource::kProbabilities;
  std::string behaviour_prob = "behaviour_prob";
  std::string target_prob = "target_prob";
  std::string log_ratio = "log_ratio";
  std::string xi = "xi";
  /// Discrete actions: mu and pi are probabilities (> 1 is refused). Continuous: densities.
  bool discrete_actions = true;
  /// The target policy pi, instead of a target_prob column (weights: probabilities).
  core::TargetPolicy target_policy;
  std::vector<std::string> x, x_next;  ///< CSV columns of x and x' (features.kind: columns)
  double gamma = 0.0;                  ///< the discount, in (0, 1); required
  core::FeatureSpec features;          ///< scenario.features (state_dim set from the data's)
};

struct ScenarioConfig {
  ScenarioKind kind = ScenarioKind::kAuvLqr;
  core::AuvParams auv;                    ///< auv_lqr; `samples` holds N for every kind (samples())
  core::FiniteMdpParams mdp;              ///< finite_mdp; its `samples` is ignored: problem::build_model uses samples()
  DatasetConfig dataset;                  ///< dataset
  core::ImportanceMode importance = core::ImportanceMode::kOnPolicy;
  double ess_warn_fraction = 0.1;         ///< warn when ESS < fraction * N (exact mode), in (0, 1]
  /// N, transitions per agent: auv_lqr and finite_mdp (every agent the same); 0 for dataset,
  /// where each agent's N is that of its file.
  int samples() const { return kind == ScenarioKind::kDataset ? 0 : auv.samples; }
  double gamma() const {
    return kind == ScenarioKind::kAuvLqr ? auv.gamma : kind == ScenarioKind::kFiniteMdp ? mdp.gamma : dataset.gamma;
  }
  /// The feature dimension M: 3 for auv_lqr, scenario.mdp.features for finite_mdp, that of
  /// scenario.features for dataset.
  int features() const;
};

struct RunConfig {
  std::string name;                       ///< display name, unique (defaults to the kind's name)
  core::AlgorithmKind kind = core::AlgorithmKind::kFastDiffusion;
  core::StepSchedule steps;               ///< mu_theta > 0, mu_omega > 0, decay >= 0
  /// `mu_theta: auto` and `mu_omega: auto` (fast_diffusion only, both or neither, decay 0):
  /// steps.mu_* are 0 here and are derived from the data before the first iteration
  /// (core/step_rule.hpp; problem::resolve_steps).
  bool auto_steps = false;
};

struct AlgorithmConfig {
  std::int64_t epochs = 2000;             ///< >= 1
  int minibatch = 2;                      ///< B >= 1, must divide scenario.samples (not for dataset)
  /// J, the minibatches of an epoch (dataset only, required there: the agents' N differ, and an
  /// epoch is J rounds of the whole network); each agent splits its N_k transitions into J
  /// minibatches of floor(N_k/J) or floor(N_k/J) + 1 (core::Minibatches).
  int iterations = 0;
  double eta = 1e-4;                      ///< > 0
  core::Regulariser U = core::Regulariser::kIdentity;
  std::vector<double> theta_prior;        ///< empty = zeros; else M entries (M=3 for auv_lqr)
  std::optional<double> q;                ///< q_k; absent ("auto") = 1/K
  core::InitialPoint init = core::InitialPoint::kZeros;
  double init_scale = 1.0;
  double divergence_norm = 1e8;           ///< > 0
  /// > 1. A run whose mean squared empirical error at an epoch end exceeds this many times its
  /// value at epoch 0 is reported diverged (problem::detect_error_growth), even while every iterate
  /// stays below divergence_norm. A verdict on the recorded curve: the agents do not use it, so it
  /// is not part of the configuration's canonical text.
  double divergence_growth = 1e4;
  /// > 0; 0 = off (the default): the stopping rule (docs/algorithm.md, "Stopping with no centre").
  /// A run ends before `epochs` once, at some epoch end, every agent's relative change over the
  /// epoch and its relative disagreement with its neighbours are both <= tolerance, which the
  /// agents find out together in a vote (core::AgentRunner::Options::tolerance). Constant steps
  /// only (every run's decay 0). Part of the canonical text when set.
  double tolerance = 0.0;
  std::vector<RunConfig> runs;            ///< at least one; default: the three algorithms
};

struct OutputConfig {
  std::string dir = "results";            ///< results folder (created)
  bool export_dataset = true;             ///< write dataset/ and combination matrix
  bool plot = true;                       ///< write figure1.png with gnuplot
  bool progress = true;                   ///< terminal progress display
  /// fdpe-sim also runs each agent alone on its own data (the first Fast Diffusion run), and
  /// writes alone.csv and alone.png next to the network's results (docs/outputs.md).
  bool alone = false;
};

struct AgentConfig {
  /// Where fdpe-agent keeps its checkpoints and its own copy of its dataset (one folder per
  /// agent: "{id}" in the path is replaced by the agent id). Empty = <output.dir>/state/agent-{id}.
  /// systemd's StateDirectory= points here.
  std::string state_dir;
  std::int64_t checkpoint_every_epochs = 1;  ///< >= 1: a checkpoint every this many epochs (and at every run end)
  /// >= 1: and at most this many rounds apart, inside epochs when checkpoint_every_epochs x J is
  /// longer (so that the rounds neighbours keep for a restart do not grow with the dataset).
  std::int64_t checkpoint_max_rounds = 1000;
  /// >= 0: at most one "epoch" log line per this many seconds, besides a run's first and last
  /// epoch and an epoch with a decided vote (0: every epoch). Not in the fingerprint.
  double epoch_log_interval_s = 0.25;
};


struct Config {
  std::string source = "<memory>";  ///< file the config came from (for messages)
  SwarmConfig swarm;
  TopologyConfig topology;
  ScenarioConfig scenario;
  AlgorithmConfig algorithm;
  OutputConfig output;
  AgentConfig agent;
  DdsConfig dds;

  /// q_k for every agent: algorithm.q or 1/K.
  double q() const { return algorithm.q ? *algorithm.q : 1.0 / swarm.agents; }
  /// J, the rounds of an epoch: algorithm.iterations for dataset, else samples / minibatch.
  int iterations_per_epoch() const {
    return scenario.kind == ScenarioKind::kDataset ? algorithm.iterations
                                                   : scenario.samples() / std::max(1, algorithm.minibatch);
  }
  /// theta_prior as a vector of M entries (zeros when not given).
  Eigen::VectorXd theta_prior(int M) const;
};

// The sizes a config may have because the DDS wire types bound them (kMaxAgents, kMaxSamples,
// kMaxRunIdLength, kMaxFeatures) are in dds_config.hpp, with DdsConfig.
static_assert(kMaxFeatures == core::kMaxMdpFeatures, "a combine vector holds 2M values of the largest finite-MDP M");
static_assert(kMaxMdpStates == core::kMaxMdpStates, "the trajectory's behaviour table holds one value per state");

/// A rough estimate of the memory a configuration needs: per transition its raw and feature-space
/// forms (about 330 bytes for the AUV's 3 features), per swarm the K x K combination matrix.
/// The simulator holds every agent; an agent process holds its own data.
struct MemoryEstimate {
  double simulator_bytes = 0;
  double agent_bytes = 0;
};
MemoryEstimate estimate_memory(int agents, int samples, int features = 3);
/// "1.5 GiB", "320 MiB", ...
std::string format_bytes(double bytes);

/// Parses YAML text. `source` names it in error messages. Throws ConfigError.
Config parse_config(const std::string& yaml_text, const std::string& source);
/// Reads and parses a file. Throws ConfigError ("<path>: cannot read ...") when unreadable.
Config load_config(const std::string& path);
/// For the DDS services, before they start: the files the config refers to exist here
/// (dds.profiles). Loading does not check them, so that a config can be written for another
/// host or container. Throws ConfigError "<source>: dds.profiles <path> is not a readable file".
void check_dds_files(const Config& cfg);
/// `--peers A,B` of fdpe-agent and fdpe-datagen (fdpe-swarm up --hosts passes its hosts):
/// replaces dds.peers. Throws ConfigError naming an entry that is not an IPv4 address, or when
/// the config also lists Discovery Servers.
void override_peers(Config& cfg, const std::vector<std::string>& peers);

/// The fields that determine the bits an agent computes and exchanges (swarm, topology,
/// scenario, algorithm, agent.checkpoint_every_epochs, and agent.checkpoint_max_rounds where it
/// binds), as canonical text: one "path=value" line each, doubles in hexadecimal floating
/// point. Two agents cooperate only when these agree; a checkpoint resumes only under the same. Output folders, DDS settings and timeouts are left out.
std::string canonical_text(const Config& cfg);
/// The configuration fingerprint: the first 8 bytes of the SHA-256 of a canonical text, big-endian.
std::uint64_t fingerprint_of(const std::string& canonical_text);
/// fingerprint_of(canonical_text(cfg)): what agents compare in their handshake and checkpoints.
std::uint64_t fingerprint(const Config& cfg);
/// agent.state_dir for agent `id`, with "{id}" replaced and the default applied.
std::string state_dir_of(const Config& cfg, int id);
/// scenario.dataset.path for agent `id`, with "{id}" replaced (a fleet file's path as it is).
std::string dataset_path_of(const Config& cfg, int id);
/// True when scenario.dataset.path has no "{id}": one file holds every agent's rows.
bool dataset_is_fleet_file(const Config& cfg);
/// The built-in default (config/auv-default.yaml as embedded at build time).
Config default_config();
/// The embedded text of the default config.
const std::string& default_config_text();

}  // namespace fdpe::config
