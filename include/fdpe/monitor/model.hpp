#pragma once
// The swarm as its log lines tell it: a pure model fed one line at a time (the agents' JSON log
// lines of docs/operations.md, the launcher's and the data generator's), or one status sample of
// the DDS topic fdpe_status at a time, from which snapshot() derives every agent's state, progress,
// errors, restarts and silence. No I/O, no clock of its own: every call that needs the time is
// given it (seconds since the Unix epoch, UTC), so tests drive it with any clock.
//
// Order independence: lines of different files arrive in no particular order (one file is read
// after another), so the state is derived from the lines' own timestamps ("ts"), not from the
// order in which they were fed. Lines of one agent are expected in their file's order.
//
// Thread safety: none; use one model from one thread.
#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace fdpe::monitor {

/// What an agent is doing, as derived by SwarmModel::snapshot() (docs/monitoring.md, "States").
enum class AgentState {
  kUnknown,       ///< no line of this agent yet (K is known from another agent's agent_start)
  kWaitingData,   ///< started, waiting for its trajectory (fdpe-datagen)
  kStartBarrier,  ///< has its data, handshaking with its neighbours
  kRunning,       ///< computing epochs
  kWaiting,       ///< its last line is a `waiting` line: waiting for neighbour vectors, a rejoin, ...
  kEndBarrier,    ///< every run computed, waiting for its neighbours to finish
  kFinished,      ///< agent_end with exit code 0, already_complete, or the launcher's process_done
  kStopped,       ///< stopped on request (exit code 5, the launcher's process_stopped)
  kFailed,        ///< agent_end with another exit code, process_failed, or peer_failed about it
  kLost,          ///< a neighbour reported it lost (peer_lost) after its last line, not recovered since
  kStalled,       ///< no line for longer than the stall threshold
  kRestarting,    ///< killed or exited and restarted by the launcher, or a start after the first
                  ///< (agent_start start > 1 or resumed_from) that is not computing yet
};

/// The state's name as shown and in the JSON ("waiting_data", "start_barrier", "running", ...).
const char* to_string(AgentState s);
/// States that must stand out: failed, lost, stalled, restarting.
bool stands_out(AgentState s);

/// Seconds since the Unix epoch of an ISO-8601 UTC time "YYYY-MM-DDTHH:MM:SS[.fraction]Z" (the
/// logs' "ts"); nullopt when malformed.
std::optional<double> parse_timestamp(std::string_view ts);
/// The inverse, with microseconds: "2026-01-02T03:04:05.678901Z".
std::string format_timestamp(double unix_s);

/// The acceptance rule of every line: the JSON object of one log line (surrounding white space
/// and a prefix before its first '{', such as docker-compose's "agent-3  | ", ignored), or
/// nullopt when it is not a JSON object with a string "event" (text-format lines, garbage,
/// truncated JSON) or is empty (*empty set then). Never throws.
std::optional<nlohmann::json> parse_line(std::string_view line, bool* empty = nullptr);

/// The agent a launcher line's "process" names: "fdpe-agent 3" -> 3; -1 for anything else.
int agent_of_process(const std::string& process);

/// One sample of the DDS status topic, translated by the caller (the monitor's --dds mode) from
/// dds::AgentStatus with the config's run names, so that this header needs no DDS.
struct StatusUpdate {
  int agent = 0;
  std::uint64_t incarnation = 0;
  int run_index = 0;              ///< index into the configured runs
  std::string run, algorithm;     ///< that run's name and algorithm
  int runs = 0;                   ///< configured runs
  std::int64_t epoch = 0, epochs = 0;
  std::string state;              ///< the status's state: waiting_data, data_received, running, finished, done, stopped, failed, no_data
  double sq_emp_error = 0.0, sq_error = 0.0;  ///< NaN when unknown
  double ts = 0.0;                ///< sender's clock, Unix seconds; <= 0: the time it was fed
  int iterations_per_epoch = 0;   ///< J, to derive iterations/s from the epoch rate (0: unknown)
};

/// One agent as snapshot() shows it. NaN for unknown numbers, -1 for unknown indices.
struct AgentView {
  int agent = 0;
  AgentState state = AgentState::kUnknown;
  std::string detail;              ///< what it waits for, why it failed, who reported it lost, ...
  bool alive = false;              ///< a running process that spoke within the stall threshold
  bool stalled = false;            ///< not finished and silent for longer than the stall threshold
  std::string run, algorithm;      ///< current (or last) run
  int run_index = -1, runs = 0;
  std::int64_t epoch = -1, epochs = 0;  ///< epochs completed in the current run, of E
  double sq_emp_error, sq_error, iterations_per_s;  ///< from its last epoch line
  int restarts = 0;                ///< max(starts seen - 1, launcher restarts, new incarnations)
  int start = 0;                   ///< `start` of its last agent_start (1 = first start)
  std::optional<int> exit_code;    ///< of its last agent_end, or the launcher's process_* line
  double last_line = 0.0;          ///< Unix seconds of its last line (0: none)
  double since_last_line_s;        ///< now - last_line (NaN: none)
  std::uint64_t lines = 0;         ///< its own lines fed
  std::vector<int> lost_reported_by;  ///< neighbours whose peer_lost about it is still current
  AgentView();
};

/// The network summary line.
struct Summary {
  int agents = 0;            ///< K: from agent_start ("agents") or the config, else the highest id + 1
  int seen = 0;              ///< agents with at least one line
  int alive = 0, finished = 0, failed = 0, stopped = 0, lost = 0, stalled = 0, restarting = 0;
  int restarts = 0;          ///< over all agents
  int slowest_agent = -1;    ///< least progress (run index, then epoch); finished agents count as done
  std::string slowest_run;
  int slowest_run_index = -1;
  std::int64_t slowest_epoch = -1, slowest_epochs = 0;
  double mean_sq_emp_error;  ///< over agents with a finite value (NaN: none)
  int error_agents = 0;      ///< how many agents that mean is over
  Summary();
};

struct Snapshot {
  double now = 0.0;
  double stall_after_s = 0.0;     ///< the threshold used
  std::vector<AgentView> agents;  ///< by id: every agent seen, and 0..K-1
  Summary summary;
  std::uint64_t lines = 0;        ///< non-empty lines fed
  std::uint64_t skipped = 0;      ///< of those, not a JSON log object (text-format lines, garbage)
  std::string datagen;            ///< fdpe-datagen's last event ("" if none)
};

struct ModelOptions {
  /// Fixed stall threshold (--stall-after); unset = derived (stall_threshold()).
  std::optional<double> stall_after_s;
  double min_stall_s = 10.0;  ///< the derived threshold is never below this
  int agents = 0;             ///< K when known beforehand (--dds: the config); 0 = from the logs
};

/// Estimates how long an agent may legitimately stay silent, from what the logs show: the
/// interval of `waiting` lines (dds.log_interval_s, from consecutive `waited_s`) and the
/// duration of epochs (consecutive `epoch` lines). Shared by the model and the plot.
class SilenceEstimator {
 public:
  /// One line of `agent` at Unix time `ts` (event and the line's object).
  void observe(int agent, double ts, const std::string& event, const nlohmann::json& line);
  /// max(min_s, 3 x the waiting interval, 3 x the median epoch duration).
  double threshold(double min_s) const;

 private:
  struct Last {
    std::string waiting_for;
    double waited_s = -1.0;
    std::string run;
    std::int64_t epoch = -1;
    double epoch_ts = 0.0;
  };
  std::map<int, Last> last_;
  double waiting_interval_s_ = 0.0;
  std::vector<double> epoch_s_;  ///< the last kEpochSamples epoch durations (a ring)
  std::size_t next_ = 0;
};

class SwarmModel {
 public:
  explicit SwarmModel(ModelOptions opts = {});
  ~SwarmModel();
  SwarmModel(SwarmModel&&) noexcept;
  SwarmModel& operator=(SwarmModel&&) noexcept;

  /// Feeds one line (its newline removed or not). Empty lines are ignored. A line that is not a
  /// JSON object with a string "event" (text-format lines, garbage, truncated JSON) is counted in
  /// skipped() and otherwise ignored; so is one of another service that names no agent. A
  /// line prefixed by something before its '{' (docker-compose's "name  | ") is accepted.
  /// `now`: the time of a line without a valid "ts". Returns whether the line was used. Never
  /// throws on bad input.
  bool feed(std::string_view line, double now);
  /// The same for a parsed line.
  bool feed_json(const nlohmann::json& line, double now);
  /// One DDS status sample (--dds). A new incarnation of a known agent counts as a restart.
  void feed_status(const StatusUpdate& s, double now);

  /// Every agent's state at `now` (Unix seconds), and the summary.
  Snapshot snapshot(double now) const;
  /// The stall threshold in use: ModelOptions::stall_after_s, else derived from the lines so far.
  double stall_threshold() const;
  std::uint64_t lines() const;
  std::uint64_t skipped() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::monitor
