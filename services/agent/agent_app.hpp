#pragma once
// fdpe-agent's application object: one agent of the swarm. It wires together the state
// directory (checkpoints, its own dataset copy), the DDS participant and topics, the exchange,
// the shared core::AgentRunner and the observers that log, report status and checkpoint. The
// iteration loop is the runner's; nothing here steps rounds.
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/agent/state.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/report/agent_results.hpp"

namespace fdpe::dds {
class Participant;
class DdsNeighbourExchange;
}  // namespace fdpe::dds

namespace fdpe::services {

struct AgentOptions {
  int id = -1;                    ///< agent id in [0, swarm.agents)
  int participant_id = -1;        ///< RTPS participant id (-1: Fast DDS picks one)
  std::vector<std::string> only;  ///< run only these runs (by name); empty = all
  std::string results_dir;        ///< overrides output.dir
  std::string state_dir;          ///< overrides agent.state_dir
  bool fresh = false;             ///< discard any checkpoint and dataset copy first
};

class AgentApp {
 public:
  /// Validates the id against the config, locks the state directory and loads its checkpoint.
  /// Throws (one-line message, exit 2) for a bad id or config, a state directory in use, a
  /// checkpoint of another run or configuration (without --fresh), or checkpoints that are all
  /// damaged.
  AgentApp(config::Config cfg, AgentOptions opts);
  ~AgentApp();
  /// Runs the agent to completion. Returns an ExitCode: 0 done, 2 the neighbours run another
  /// configuration or are out of reach, 3 timeout or peer lost, 4 diverged, 5 stopped by
  /// signal, 7 a neighbour's replayed vector differed. Throws std::runtime_error for DDS set-up
  /// failures.
  int run();
  /// Thread-safe: wakes every wait; run() returns kExitStopped soon after.
  void stop() { stop_.request_stop(); }

 private:
  // run()'s steps and what they share (agent_app.cpp).
  struct Plan;
  class StatusBoard;
  class Observers;

  /// scenario.kind dataset: agents/agent-<id>.value.json, the runs' final thetas as a value
  /// function (report/value_file.hpp).
  void write_value(const std::vector<report::AgentRunResult>& runs) const;
  void log_start(const std::vector<int>& neighbours, std::uint64_t incarnation) const;
  std::optional<problem::AgentData> load_log(int J, std::string* digest) const;
  report::AgentResults results_of_this_start(int degree) const;
  int report_already_complete(const Plan& plan) const;
  std::optional<core::RawDataset> load_data_copy() const;
  int receive_data(dds::Participant& participant, StatusBoard& board, std::optional<core::RawDataset>* raw);
  problem::AgentData agent_data_of(const problem::Model& model, std::optional<problem::AgentData>* logged,
                                   std::optional<core::RawDataset>* raw) const;
  core::AgentRunner::Options runner_options(const Plan& plan, const problem::AgentData& data,
                                            const core::ProblemSpec& spec) const;
  int end_session(core::RunnerOutcome outcome, const core::AgentRunner& runner,
                  const dds::DdsNeighbourExchange& exchange, Observers& observers, StatusBoard& board,
                  const Plan& plan);

  config::Config cfg_;
  AgentOptions opts_;
  core::StopSource stop_;
  std::uint64_t fingerprint_ = 0;
  std::uint32_t starts_before_ = 0;
  std::unique_ptr<agent::AgentState> state_;
  std::optional<agent::AgentCheckpoint> checkpoint_;
  std::uint64_t checkpoint_generation_ = 0;
};

}  // namespace fdpe::services
