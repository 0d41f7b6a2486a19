#pragma once
// The problem a network run solves, from a Config: the graph, the scenario's model, each agent's
// data in feature space, the network's estimates and references, and the algorithm factory.
// The simulator, the data generator, the agents and the report all use these (none of them
// needs the simulator to know what problem it runs), so they agree bit for bit.
#include <Eigen/Dense>
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/finite_mdp.hpp"
#include "fdpe/core/logged.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/core/problem.hpp"
#include "fdpe/core/step_rule.hpp"
#include "fdpe/core/topology.hpp"

namespace fdpe::problem {

/// The network: graph and combination matrix L, validated for the configured runs.
struct Network {
  core::Graph graph;
  Eigen::MatrixXd L;
};

/// Builds the graph (random geometric or explicit) and L. Validates Assumption 2, and
/// (I+L)/2 > 0 when any run is Fast Diffusion (refusing the averaging rule for it).
/// Throws core::TopologyError with a one-line message.
Network build_network(const config::Config& cfg);

/// The scenario's model, from the configuration alone (no data): every process derives it.
struct Model {
  config::ScenarioKind kind = config::ScenarioKind::kAuvLqr;
  core::LqrSolution lqr;                       ///< auv_lqr only
  std::shared_ptr<const core::FiniteMdp> mdp;  ///< finite_mdp only
  int dataset_features = 0;                    ///< dataset only: M of scenario.features
  int features() const;                        ///< M
};
Model build_model(const config::Config& cfg);

/// Agent k's raw data, drawn from its own stream (seed, k, kData).
core::RawDataset generate_dataset(const config::Config& cfg, const Model& model, int agent);

/// Features, importance weights and diagnostics of one agent from its raw data.
struct AgentData {
  std::shared_ptr<const core::LocalDataset> data;
  core::ImportanceDiagnostics importance;
};
AgentData build_agent_data(const config::Config& cfg, const Model& model, const core::RawDataset& raw);

/// scenario.kind dataset: what an agent's log was (problem::load_agent_log).
struct LogInfo {
  std::string file;
  std::string digest;        ///< problem::log_digest
  core::LogSummary summary;  ///< transitions, terminal, truncated, zero weights
  std::size_t episodes = 0;  ///< HDF5
};
/// scenario.kind dataset: agent `id`'s data from its own file (features and weights computed
/// here), and what the file was. Throws problem::DatasetError (one line: file, row, column).
AgentData load_agent_data(const config::Config& cfg, int id, LogInfo* info = nullptr);

/// How well posed the network's problem is: the eigenvalues of its C, the singular values of its
/// A, and the condition number of the matrix H = A^T C^-1 A + eta U that theta_emp solves with.
struct NetworkConditioning {
  core::Conditioning estimates;  ///< of the network's A and C
  double min_eig_H = 0.0, max_eig_H = 0.0;
  double condition_number() const { return min_eig_H > 0 ? max_eig_H / min_eig_H : INFINITY; }
};
NetworkConditioning network_conditioning(const core::Estimates& est, double eta);

/// finite_mdp: how one agent's own empirical problem compares with the network's.
struct LoneAgent {
  int agent = 0;
  core::Conditioning conditioning;  ///< of its own A_k, C_k
  int states_seen = 0;              ///< distinct states in its data
  int features_seen = 0;            ///< features nonzero somewhere in its data
};

/// The whole scenario for in-process runs and for the data generator. finite_mdp: throws
/// core::InvalidArgument with a one-line message when the network's data does not identify the
/// problem (its C = sum_k tau_k C_k is singular: some feature no agent's data reaches).
struct Scenario {
  Network net;
  Model model;
  std::vector<core::RawDataset> raw;
  std::vector<AgentData> agents;
  std::vector<double> tau;      ///< tau_k = q_k * J
  core::ProblemSpec problem;
  core::Estimates estimates;    ///< network A, b, C, U
  core::SaddlePoint empirical;  ///< theta_emp, omega_emp (eq. 36)
  Eigen::VectorXd theta_o;      ///< true value parameters (AUV: [W11, W22, 2 W12]; MDP: eq. 11 under D^M)
  std::optional<core::MdpSolution> mdp;  ///< finite_mdp: v_pi, D^M and the expected A, b, C
  std::vector<LoneAgent> lone;  ///< finite_mdp and dataset: each agent's own problem (empty for auv_lqr)
  std::vector<LogInfo> logs;    ///< dataset: each agent's file
  NetworkConditioning conditioning;  ///< of the network's problem
  int iterations = 1;   ///< J, the minibatches of an epoch (config::Config::iterations_per_epoch)
  /// When a run has auto steps: each agent's core::local_step_edges (its agreement vector), and
  /// their minimum, the network's edges (what the agreement rounds arrive at, bit for bit).
  std::vector<core::BlockSteps> agent_step_edges;
  std::optional<core::BlockSteps> step_edges;
  int K() const { return net.graph.num_agents; }
  int J() const { return iterations; }
  /// The references the data allows: theta_o is empty for dataset (no model; the logs' true
  /// value is unknown), theta_emp is the network's empirical saddle point.
  bool has_theta_o() const { return theta_o.size() > 0; }
};
Scenario build_scenario(const config::Config& cfg);
/// The parts of a Scenario the configuration alone gives (network, model, problem constants, J),
/// without any agent's data: for reports on a host that cannot read the agents' logs.
Scenario network_only(const config::Config& cfg);

/// The problem constants (eta, U, theta_prior) for feature dimension M.
core::ProblemSpec problem_spec(const config::Config& cfg, int M);
/// Algorithm parameters of one run (an auto run's steps stay 0: algorithm_factory derives them
/// from the agreed edges).
core::AlgorithmParams algorithm_params(const config::Config& cfg, const config::RunConfig& run);
/// The run with numeric steps: an auto run gets core::auto_steps(edges, cfg.q()) (auto_steps
/// stays true, for the reports); any other run is returned as it is.
config::RunConfig resolve_steps(const config::RunConfig& run, const core::BlockSteps& edges, double q);
/// True when some run of cfg has auto steps.
bool needs_step_edges(const config::Config& cfg);
/// The session's agreement rounds: the graph's diameter when some run has auto steps (after
/// that many min-combines every agent holds the network's minimum), else 0.
std::int32_t agreement_rounds(const config::Config& cfg, const Network& net);
/// An agent's agreement vector for its edges, and back.
std::vector<double> agreement_of(const core::BlockSteps& edges);
core::BlockSteps edges_of(const std::vector<double>& agreed);

/// Agent `agent`'s algorithm factory for AgentRunner: run i of the session is runs[i]. Shared
/// by the simulator and fdpe-agent, so that both build exactly the same objects. `net` must
/// outlive the factory.
core::AgentRunner::Factory algorithm_factory(const config::Config& cfg, std::vector<config::RunConfig> runs,
                                             int agent, std::shared_ptr<const core::LocalDataset> data,
                                             core::ProblemSpec spec, const Network& net);

/// The factor run_alone applies to the steps: min(1, ||C|| / ||C_k||, ||A|| / ||A_k||) with the
/// network's C and A per unit of tau (spectral norms). An agent's own curvature is larger than
/// the network's average where its data is concentrated on few features, and the network's steps
/// would make it diverge: the comparison is then about the problem, not about the step.
double alone_step_scale(const Scenario& sc, int agent, core::Regulariser U);

}  // namespace fdpe::problem
