#pragma once
// value.json: the answer of a run as a value function V(s) = theta^T f(s) that anyone can
// evaluate (docs/outputs.md, "value.json"; docs/datasets.md shows it in a few lines of Python).
// fdpe-agent writes one per agent (agents/agent-<k>.value.json, its own theta), fdpe-sim and
// fdpe-swarm one for the network (value.json, the mean theta of the agents, which agree to the
// disagreement the summary reports). fdpe-value evaluates it on a CSV of states. One schema type
// with to_json/from_json for the writers and the readers.
//
// The feature map is written out explicitly, so that a reader needs no FDPE: the monomials of
// quadratic and polynomial features as lists of state indices, the rbf centres and width, the
// tiles' grid, the number of one_hot states; for columns, the names of the x columns.
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/features.hpp"
#include "fdpe/problem/results.hpp"

namespace fdpe::report {

/// One run's answer.
struct ValueRun {
  std::string name;
  core::AlgorithmKind kind = core::AlgorithmKind::kFastDiffusion;
  std::int64_t epochs = 0;          ///< epochs completed
  std::int64_t stopped_epoch = -1;  ///< the stopping rule ended it there (-1: it ran to the cap)
  bool diverged = false;
  std::vector<double> theta;        ///< M entries
};

struct ValueFunction {
  std::string run_id;
  std::uint64_t fingerprint = 0;    ///< of the configuration (agent::fingerprint_of)
  int agent = -1;                   ///< the agent whose theta this is; -1: the network's mean
  double gamma = 0.0;
  core::FeatureSpec features;
  std::vector<std::string> state_columns;  ///< what a states CSV holds (x columns for columns features)
  std::vector<ValueRun> runs;

  int M() const;
  /// V(s) of run `run` (an index of runs): theta^T f(s), s of features.state_dim entries (x of M
  /// entries for columns features). Throws core::InvalidArgument for a state the features do not
  /// map (one_hot: not an index), naming the value.
  double value(std::size_t run, const double* s) const;
  /// The index of the run named `name` (empty: the first); throws core::InvalidArgument naming
  /// the runs there are.
  std::size_t run_index(const std::string& name) const;
};

/// The value function of a configuration (scenario.kind dataset: its features and columns).
/// REQUIRES cfg.scenario.kind == dataset.
ValueFunction value_function(const config::Config& cfg, std::uint64_t fingerprint, int agent);

/// The network's value function (agent -1): per run, the mean of the agents' final thetas.
/// REQUIRES cfg.scenario.kind == dataset.
ValueFunction network_value_function(const config::Config& cfg, const std::vector<problem::RunResult>& runs);

void to_json(nlohmann::json& j, const ValueFunction& v);
/// Throws nlohmann::json::exception or core::InvalidArgument for a file that is not fdpe-value/1.
void from_json(const nlohmann::json& j, ValueFunction& v);

/// Writes it atomically; throws std::runtime_error naming the path.
void write_value_file(const std::filesystem::path& path, const ValueFunction& v);
/// Throws std::runtime_error "<path>: <what is wrong>".
ValueFunction read_value_file(const std::filesystem::path& path);

}  // namespace fdpe::report
