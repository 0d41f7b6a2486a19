#pragma once
// What fdpe-swarm adds to its runtime::Supervisor: observers that read the agents' DDS status
// topic and act on it. AgentTracker follows each agent's progress, deaths and recoveries;
// DatagenRule decides a data generator's failure by whether every agent has its data;
// ChaosMonkey carries out --chaos-kills; ProgressReport prints the progress line and logs what
// the launcher waits for. All of them run on the supervisor's thread (one thread in all).
#include <chrono>
#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/runtime/supervisor.hpp"

namespace fdpe::services {

struct SwarmOptions;

using Clock = runtime::Supervisor::Clock;
using ChildId = runtime::Supervisor::ChildId;

/// The launcher's view of one agent.
struct AgentTrack {
  ChildId child = 0;  ///< its process in the supervisor
  /// Progress (run * epochs + epoch; the session's total once done) and when it last changed.
  std::optional<std::pair<std::int64_t, Clock::time_point>> progress;
  std::optional<double> epoch_s;  ///< its last epoch's duration
  // Recovery of the last restart: from the death to the first status of a new incarnation past
  // the progress at death (a late sample of the dead process must not count).
  std::optional<Clock::time_point> died_at;
  std::int64_t progress_at_death = -1;
  std::uint64_t incarnation = 0;       ///< of the last status seen from this agent
  std::uint64_t dead_incarnation = 0;  ///< the incarnation that died
  double lost_s = 0.0;
  std::vector<double> recoveries_s;
};

/// Follows each agent's progress from the status topic, and its deaths (restarts, chaos kills)
/// and recoveries (logged: recovered {process, down_s, progress[, at_exit]}).
class AgentTracker : public runtime::Supervisor::Observer {
 public:
  /// `agents[k]`: agent k's process. `statuses` must outlive the tracker.
  AgentTracker(const runtime::Supervisor& sup, const std::vector<ChildId>& agents, dds::StatusSubscriber& statuses,
               const config::Config& cfg);
  void on_exited(ChildId id, const runtime::Supervisor::Child& c, Clock::time_point now) override;
  void on_restarting(ChildId id, const runtime::Supervisor::Child& c, Clock::time_point now) override;
  void on_tick(Clock::time_point now) override;

  /// The statuses as read at the last tick. REQUIRES: after this tracker's first on_tick (add
  /// it before the observers that read it).
  const dds::StatusSubscriber::StatusMap& statuses() const { return *latest_; }
  dds::StatusSubscriber& subscriber() { return statuses_; }
  std::vector<AgentTrack>& agents() { return agents_; }
  const std::vector<AgentTrack>& agents() const { return agents_; }
  /// The agent whose process `id` is, or -1.
  int agent_of(ChildId id) const;
  std::int64_t total_progress() const { return total_progress_; }

  int waiting_recovery = -1;  ///< the last chaos victim, until it has recovered

 private:
  void recovered(int k, Clock::time_point now, std::int64_t progress, bool at_exit);

  const runtime::Supervisor& sup_;
  dds::StatusSubscriber& statuses_;
  const dds::StatusSubscriber::StatusMap* latest_ = nullptr;
  std::vector<AgentTrack> agents_;
  std::int64_t epochs_;
  std::int64_t total_progress_;
};

/// A data generator that exits with an error after it has delivered (its wait for
/// confirmations timed out on a loaded host, issue 11) is no failure when every agent has its
/// data: an agent has it when its status says so, or when it exited 0. Such an exit is held
/// (neither restarted nor failed) and judged within kDatagenGraceS, since the agents' statuses
/// may trail the generator's own view: ignored (datagen_exit_ignored) when every agent has its
/// data by then, else the swarm fails (process_failed with agents_without_data).
class DatagenRule : public runtime::Supervisor::Observer {
 public:
  DatagenRule(runtime::Supervisor& sup, ChildId datagen, AgentTracker& agents);
  runtime::Supervisor::FailureAction on_failed(ChildId id, const runtime::Supervisor::Child& c, bool restartable,
                                               Clock::time_point now) override;
  void on_tick(Clock::time_point now) override;
  /// Every process is gone with the generator's failure still pending (it is often the last to
  /// exit): settles it now, counting the agents that exited 0. Call after Supervisor::run().
  void settle();
  bool exit_ignored() const { return exit_ignored_; }  ///< the generator's error exit did not count

 private:
  int agents_with_data() const;
  void judge(bool final);

  runtime::Supervisor& sup_;
  ChildId datagen_;
  AgentTracker& agents_;
  std::optional<Clock::time_point> failed_at_;  ///< the generator exited with an error, not yet judged
  bool exit_ignored_ = false;                   ///< ... and every agent had its data
};

/// The kill plan of --chaos-kills: who, and at what progress (run * epochs + epoch) of the
/// victim, drawn from the seed; the moment within the epoch is drawn when the point is reached.
struct ChaosPlan {
  struct Kill {
    int agent;
    std::int64_t at_progress;
    double delay_fraction;  ///< of the victim's last epoch duration, after it reached at_progress
  };
  std::vector<Kill> kills;
};
ChaosPlan make_chaos_plan(const SwarmOptions& o, int K, std::int64_t total_progress);

/// Carries out a ChaosPlan: SIGKILLs each victim once it reached its point (chaos_kill), one kill
/// at a time (the next waits until the previous victim has recovered), never during a stop.
class ChaosMonkey : public runtime::Supervisor::Observer {
 public:
  ChaosMonkey(runtime::Supervisor& sup, AgentTracker& agents, ChaosPlan plan);
  void on_tick(Clock::time_point now) override;
  Clock::time_point next_deadline() const override { return kill_at_; }

 private:
  runtime::Supervisor& sup_;
  AgentTracker& agents_;
  ChaosPlan plan_;
  std::size_t next_kill_ = 0;
  Clock::time_point kill_at_ = Clock::time_point::max();  ///< when the next chaos kill falls due
};

/// The live progress line (`progress`: every 250 ms on a terminal, else every 2 s, one line
/// each) and, every 10 x dds.log_interval_s (at least 10 s), the log line of what the launcher
/// waits for (waiting {for, running, first_running}), for logs and runs with --no-progress.
class ProgressReport : public runtime::Supervisor::Observer {
 public:
  ProgressReport(const runtime::Supervisor& sup, const AgentTracker& agents, const config::Config& cfg, bool progress);
  void on_tick(Clock::time_point now) override;
  /// Ends the line a terminal shows. Call after Supervisor::run().
  void finish();

 private:
  void print_line();

  const runtime::Supervisor& sup_;
  const AgentTracker& agents_;
  const config::Config& cfg_;
  bool progress_;
  bool tty_;
  Clock::time_point last_print_;
  Clock::duration log_interval_;
  Clock::time_point next_waiting_log_;
};

}  // namespace fdpe::services
