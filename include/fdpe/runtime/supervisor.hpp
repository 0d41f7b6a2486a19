#pragma once
// A supervisor of child processes, deciding what systemd's service manager decides for its
// units: named children (runtime::Subprocess), one poll() over their pidfds and a signalfd, a
// restart policy (Restart=on-failure, RestartPreventExitStatus= and a restart limit), and a stop
// that forwards SIGTERM and escalates to SIGKILL after a timeout, or at once on a second signal.
//
// What is particular to one user (progress lines, recoveries, fault injection, a rule about one
// child's failure) attaches as a Supervisor::Observer; the supervisor itself knows nothing of
// what its children compute. fdpe-swarm runs its swarm on it.
//
// Log lines (runtime/log.hpp; field "process" is the child's name, "log" its stdout_path):
//   signal {signal, action}            SIGINT/SIGTERM/SIGHUP received: the first forwards
//                                      SIGTERM, a second SIGKILLs every child
//   stopping {reason, running, sigkill_after_s}      a stop began (stop(), a signal, a failure)
//   escalating {to, still_running, after_s}          the stop timeout passed: SIGKILL
//   process_done {process}                           exited 0
//   process_stopped {process, exit_code}             exited during a stop
//   process_restarted {process, exit_code, restart, max_restarts, log}
//   process_failed {process, exit_code, restarts, log, last_line}   failed for good
//   start_failed {stopped}                           start() failed half-way
#include <chrono>
#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/runtime/subprocess.hpp"

namespace fdpe::runtime {

/// Whether a child that exited with an error is started again. Defaults written next to the fields.
struct RestartPolicy {
  /// Restart a child that exits with any code but 0 (128 + a signal included), as systemd's
  /// Restart=on-failure and compose's restart: on-failure. false: a failure is final.
  bool on_failure = false;
  int max_restarts = 5;              ///< restarts per child at most (>= 0)
  std::vector<int> permanent_codes;  ///< exit codes after which a restart cannot help: never restarted
  /// Whether a child that exited with `code` (not 0) and was restarted `restarts` times so far
  /// is started again.
  bool restarts(int code, int restarts) const;
};

struct SupervisorOptions {
  RestartPolicy restart;
  double stop_timeout_s = 10.0;         ///< after SIGTERM, children get this long before SIGKILL (> 0)
  std::chrono::milliseconds tick{250};  ///< the loop wakes (and calls on_tick) at least this often
};

/// One child: what to run, under what name.
struct ChildSpec {
  std::string name;  ///< names it in log lines ("process")
  /// How to start it. stdout_path is the child's log: named in log lines, its last line quoted
  /// when the child fails for good. A restart opens stdout_path/stderr_path for appending, so
  /// that one file tells the child's whole story. A non-empty cwd is created (with its parents)
  /// before every start.
  SpawnOptions spawn;
  /// A helper the other children need (a discovery server): started before them, it runs until
  /// every other child has exited and is then stopped (SIGTERM, SIGKILL after the stop timeout).
  /// Restarted under the policy like the others while they run.
  bool sidecar = false;
};

/// The last non-empty line of a file: "" when it has none or cannot be read.
std::string last_log_line(const std::string& path);

/// Owns named children, starts them, waits for them, restarts them under a RestartPolicy and
/// stops them on SIGINT/SIGTERM/SIGHUP, calling its observers at each step.
///
/// The life of a child that exits (in this order, once per exit):
///   - Observer::on_exited, for every exit;
///   - code 0: done (process_done);
///   - during a stop (a signal was received, stop() or fail() was called, some child failed for
///     good, or the sidecars are being stopped): stopped (process_stopped), never restarted;
///   - otherwise it failed: each Observer::on_failed may hold it (kHold: neither restarted nor
///     failed; the observer settles it, with fail() or by letting it be); else, when the policy
///     restarts it, it is started again (process_restarted, Observer::on_restarting, then the
///     start); else it failed for good (process_failed): failed() turns true and stop() begins
///     (fail fast: the other children would only wait for the missing one).
///
/// Thread safety: none; one thread constructs it, adds to it, starts and runs it. Observers run
/// on that thread, inside run(), and may call its public functions.
/// REQUIRES (of Subprocess): nothing else in the process reaps its children.
class Supervisor {
 public:
  using Clock = std::chrono::steady_clock;
  using ChildId = std::size_t;  ///< the order of add(): 0, 1, ...

  /// A child as the supervisor sees it.
  struct Child {
    ChildSpec spec;
    bool running = false;
    int code = -1;     ///< the last exit code (Subprocess's convention: 128 + signal); -1 before the first exit
    int restarts = 0;  ///< restarts so far
  };

  enum class FailureAction {
    kApplyPolicy,  ///< restart it or fail, as the policy says
    kHold,         ///< neither: the observer settles this failure itself (fail(), or nothing)
  };

  /// What a user of the supervisor adds to it. Every hook has a default that does nothing; `now`
  /// is the time the loop took after its wait. Hooks run on the supervisor's thread, in the order
  /// the observers were added.
  class Observer {
   public:
    virtual ~Observer() = default;
    /// `c` was reaped (c.running false, c.code set), before the supervisor logs or decides anything.
    virtual void on_exited(ChildId id, const Child& c, Clock::time_point now);
    /// `c` failed (not during a stop); `restartable`: the policy would restart it.
    virtual FailureAction on_failed(ChildId id, const Child& c, bool restartable, Clock::time_point now);
    /// `c` failed and is about to be started again (c.restarts counts this restart, logged).
    virtual void on_restarting(ChildId id, const Child& c, Clock::time_point now);
    /// Once per pass of the loop (a signal, an exit, a deadline, or the tick), after signals,
    /// the escalation and exits were handled.
    virtual void on_tick(Clock::time_point now);
    /// The time by which the observer next needs an on_tick; the loop wakes no later.
    /// Default: Clock::time_point::max(), none.
    virtual Clock::time_point next_deadline() const;
  };

  /// Blocks SIGINT, SIGTERM and SIGHUP in the calling thread (and so in every thread it creates
  /// afterwards) and reads them from a signalfd: construct it before any thread exists, or a
  /// thread that does not block them takes them. The mask stays blocked after destruction (a
  /// signal that arrives later stays pending). Throws std::runtime_error when signalfd fails.
  explicit Supervisor(SupervisorOptions opts);
  ~Supervisor();  ///< SIGKILLs and reaps every child still running (Subprocess's destructor)
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  /// Adds a child, not started yet. REQUIRES: before start().
  ChildId add(ChildSpec spec);
  /// Adds an observer, not owned. REQUIRES: it outlives run().
  void add_observer(Observer& o);

  /// Starts every child: the sidecars first (their clients then find them at once), then the
  /// others, each in the order added. Throws what Subprocess::spawn throws; then it has stopped
  /// (Subprocess::stop with the stop timeout, one after the other) and reaped every child it
  /// had started, and logged start_failed.
  void start();

  /// Runs until no child runs: waits, handles signals, escalates, reaps, restarts, calls the
  /// observers. Throws std::runtime_error when poll() fails, and what Subprocess::spawn throws
  /// for a restart (the children still running are then SIGKILLed by the destructor).
  void run();

  /// Begins a stop: SIGTERM to every running child, SIGKILL to those still there after the stop
  /// timeout (logged: stopping, escalating); every exit from now on is a stop, not a failure.
  /// Sends nothing once a stop has begun (stopping()).
  void stop(const std::string& reason);
  /// Declares the supervision failed, in an observer's judgement (a held failure settled): no
  /// child is restarted any more, and stop(reason) if some child still runs.
  void fail(const std::string& reason);
  /// Sends `sig` to a running child (a chaos kill); nothing once it has been reaped. A child that
  /// dies of it is then handled as any other exit.
  void signal(ChildId id, int sig);

  const Child& child(ChildId id) const;
  std::size_t size() const;
  int running_count() const;
  int signals_seen() const;       ///< SIGINT/SIGTERM/SIGHUP received so far
  bool failed() const;            ///< a child failed for good, or fail() was called
  bool stopping() const;          ///< a stop has begun (also the sidecars' stop)
  bool sidecars_stopped() const;  ///< every other child had exited and the sidecars were told to stop

 private:
  struct Entry {
    Child child;
    std::optional<Subprocess> proc;
  };
  class SignalFd;

  void launch(Entry& e, bool restart);
  void stop_sidecars_when_alone();
  void wait_for_event();
  void take_signals();
  void escalate_when_due(Clock::time_point now);
  void reap(Clock::time_point now);
  void handle_exit(ChildId id, Clock::time_point now);
  void signal_all(int sig);
  void begin_stop(const std::string& reason);

  SupervisorOptions opts_;
  std::unique_ptr<SignalFd> signals_;
  std::vector<Entry> children_;
  std::vector<Observer*> observers_;
  int signals_seen_ = 0;
  bool failed_ = false;
  bool sidecars_stopped_ = false;
  bool stop_requested_ = false;  // stop() was called
  Clock::time_point escalate_at_ = Clock::time_point::max();  ///< when a stop turns into SIGKILL
};

}  // namespace fdpe::runtime
