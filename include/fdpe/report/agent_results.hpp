#pragma once
// The results file of one agent of a DDS swarm, agents/agent-<k>.json (docs/outputs.md): what
// fdpe-agent writes and fdpe-swarm reads. One schema type with to_json/from_json for both.
// Every theta travels as IEEE-754 hex as well as decimal, so that the launcher compares bits.
#include <cstdint>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fdpe/version.hpp"
#include "fdpe/core/algorithm.hpp"

namespace fdpe::report {

/// One algorithm run of one agent.
struct AgentRunResult {
  std::string name;
  core::AlgorithmKind kind = core::AlgorithmKind::kFastDiffusion;
  std::vector<std::vector<double>> theta_per_epoch;  ///< epoch 0 (initial) .. the last completed
  bool diverged = false;
  std::string error;          ///< the divergence message
  double seconds = 0.0;       ///< wall time spent in the run, summed over the agent's restarts
  std::int64_t iterations = 0;  ///< rounds computed, summed over restarts (replayed ones counted again)
  /// The stopping rule (algorithm.tolerance): the run ended after this many epochs (-1: it did
  /// not stop early), and the last decided vote's network maxima (NaN: none yet).
  std::int64_t stopped_epoch = -1;
  double last_change = std::numeric_limits<double>::quiet_NaN();
  double last_agree = std::numeric_limits<double>::quiet_NaN();
  std::int64_t epochs_completed() const {
    return theta_per_epoch.empty() ? 0 : static_cast<std::int64_t>(theta_per_epoch.size()) - 1;
  }
  double iterations_per_s() const { return seconds > 0 ? static_cast<double>(iterations) / seconds : 0.0; }
};

struct AgentResults {
  int agent = -1;
  std::string run_id;
  int degree = -1;
  /// DDS matched counts when the start barrier passed and at the end (informational: ghosts of
  /// killed neighbours and foreign readers count too).
  int writer_matched = -1, reader_matched = -1;
  int writer_matched_at_end = -1, reader_matched_at_end = -1;
  std::uint32_t starts = 1;        ///< how many times this agent started (1 + restarts)
  int exit_code = -1;              ///< the exit code this file was written with
  /// The FDPE build that wrote the file (fdpe/version.hpp); "unknown" in files of builds before 0.1.0's.
  std::string version = fdpe::version(), commit = fdpe::commit();
  nlohmann::json counters = nlohmann::json::object();  ///< the exchange's counters (docs/dds.md)
  std::vector<AgentRunResult> runs;
};

void to_json(nlohmann::json& j, const AgentRunResult& r);
/// Throws nlohmann::json::exception (missing field, wrong type) or std::invalid_argument (bad hex).
void from_json(const nlohmann::json& j, AgentRunResult& r);
void to_json(nlohmann::json& j, const AgentResults& r);
void from_json(const nlohmann::json& j, AgentResults& r);

/// Writes the file atomically (temporary + rename, fsynced). Throws std::runtime_error naming the path.
void write_agent_results(const std::filesystem::path& path, const AgentResults& r);
/// Throws std::runtime_error "<path>: missing (the agent did not finish)" or "<path>: <what is wrong>".
AgentResults read_agent_results(const std::filesystem::path& path);

}  // namespace fdpe::report
