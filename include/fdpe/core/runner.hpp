#pragma once
// The one per-agent driver. An AgentRunner advances one agent through the runs, epochs and
// iterations of a session against a NeighbourExchange:
//
//     start barrier -> for each run: for each round: local_step, publish, collect, combine
//                   -> end barrier
//
// The simulator steps K runners round by round against an in-memory exchange; fdpe-agent runs
// one runner against the DDS exchange; the fault-injection tests step runners against
// net::MemoryNetwork. It is the same object in all three, which is why they agree bit for bit.
// Logging, status, results and checkpoints observe it (RunnerObserver); the loop does no I/O.
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/exchange.hpp"
#include "fdpe/core/stop.hpp"

namespace fdpe::core {

/// The stopping rule's vote in progress (AgentRunner::Options::tolerance; docs/algorithm.md,
/// "Stopping with no centre").
struct VoteState {
  bool in_flight = false;
  std::int64_t first_round = 0;  ///< the round number of the vote's first round
  double change = 0.0;           ///< the running network maximum of the relative change
  double agree = 0.0;            ///< ... and of the relative disagreement
  std::vector<double> prev_theta;  ///< theta at the last epoch end (the next vote's change is from it)
  bool operator==(const VoteState& o) const {
    return in_flight == o.in_flight && first_round == o.first_round && change == o.change && agree == o.agree &&
           prev_theta == o.prev_theta;
  }
};

/// What a decided vote found (RunnerObserver::on_vote).
struct VoteResult {
  std::uint32_t run = 0;
  std::int64_t epoch = 0;   ///< the epoch end whose iterates it judged (epochs done then)
  double change = 0.0;      ///< network max of |theta_k(e) - theta_k(e-1)| / |theta_k(e)|
  double agree = 0.0;       ///< network max of max_n |theta(phi_n) - theta(phi_k)| / |theta(phi_k)|
  bool stop = false;        ///< both <= tolerance
  std::int64_t stop_epochs = 0;  ///< stop: the run ends after this many epochs
};

/// Where a session stands between rounds: what a checkpoint records of the driver.
struct RunnerPosition {
  std::uint32_t run = 0;                ///< the current run; == schedule.runs once every run is done
  std::vector<std::uint8_t> algorithm;  ///< the run's AgentAlgorithm::save_state(); empty = not started
  /// What the agreement rounds agreed on (Options::agreement); empty before they are done, or
  /// when the session has none.
  std::vector<double> agreed;
  /// The stopping rule (Options::tolerance): the runs' epochs decided so far (RoundSchedule::
  /// run_epochs; empty = none stopped early) and the current run's vote.
  std::vector<std::int64_t> run_epochs;
  VoteState vote;
};

enum class RunnerPhase {
  kStarting,   ///< before the start barrier
  kAgreeSend,     ///< an agreement round (Options::agreement); next: publish the running minimum
  kAgreeReceive,  ///< an agreement round; next: collect the neighbours' and take the minimum
  kSend,       ///< next: local_step + publish
  kReceive,    ///< next: collect + combine
  kFinishing,  ///< every round done; next: the end barrier
  kDone,       ///< the session is over (see outcome())
};

enum class RunnerOutcome {
  kRunning,    ///< the session goes on
  kCompleted,  ///< every run done and the end barrier passed
  kDiverged,   ///< a run diverged (divergence() says where)
  kStopped,    ///< a stop was requested
  kTimeout,    ///< the exchange timed out (it logged what it waited for)
  kPeerLost,   ///< a neighbour is gone for good
  kFailed,     ///< the exchange refused to go on (integrity or configuration mismatch)
};

const char* to_string(RunnerOutcome o);

class AgentRunner;

/// Watches a runner (ceres' IterationCallback). Called on the runner's thread, between rounds;
/// may read the runner (algorithm(), position(), tag()) but must not step it.
class RunnerObserver {
 public:
  virtual ~RunnerObserver() = default;
  /// The start barrier passed.
  virtual void on_start(const AgentRunner&) {}
  /// A run's algorithm exists: fresh at epoch 0, or restored from a position (runner.resumed()).
  virtual void on_run_start(const AgentRunner&) {}
  /// After the last combine of an epoch (algorithm()->epoch() is the number of epochs done).
  virtual void on_epoch_end(const AgentRunner&) {}
  /// The run ended: every epoch done, or diverged (runner.divergence() is set).
  virtual void on_run_end(const AgentRunner&) {}
  /// A consistent point to persist position(): every checkpoint_interval_rounds() rounds of a run
  /// (at an epoch end or, when the interval is not a whole number of epochs, between two rounds
  /// inside an epoch), and after every completed run (position().run is then the next run).
  virtual void on_checkpoint_due(const AgentRunner&) {}
  /// The end barrier passed: the session is complete.
  virtual void on_finish(const AgentRunner&) {}
  /// A vote of the stopping rule was decided (runner.last_vote()); when it stops the run, the run
  /// ends at the end of the epoch in progress (every agent at the same round).
  virtual void on_vote(const AgentRunner&) {}
};

/// The combine vector's entries after the algorithm's 2M under the stopping rule: the running
/// network maxima of the vote in progress (relative change, relative disagreement), 0 outside a
/// vote. Neighbours' algorithms read only the first 2M.
inline constexpr int kVoteEntries = 2;

class alignas(64) AgentRunner {  // hot fields first, in one cache line
 public:
  /// Builds the algorithm of run `run` (0-based), at epoch 0. `agreed` is what the agreement
  /// rounds agreed on (empty when the session has none).
  using Factory = std::function<std::unique_ptr<AgentAlgorithm>(std::uint32_t run, const std::vector<double>& agreed)>;

  struct Options {
    /// on_checkpoint_due every this many epochs (and at every run end); 0 = at run ends only,
    /// unless checkpoint_max_rounds is set.
    std::int64_t checkpoint_every_epochs = 0;
    /// A vector to send with a non-finite entry is reported as a divergence of that epoch at
    /// once (a transport must not carry it). Off, the algorithm's own epoch-end check reports it.
    bool refuse_non_finite = false;
    /// This agent's entries for the agreement rounds: before run 0, schedule.agreement rounds in
    /// which every agent sends the entry-wise minimum of its own entries and all it has received
    /// so far (padded to the exchange's dimension with zeros, which are not combined). After as
    /// many rounds as the graph's diameter every agent holds the network's minimum, exactly (a
    /// minimum does not round), which the factory receives. Finite entries only (the exchange
    /// refuses others). Empty with schedule.agreement == 0; required otherwise.
    std::vector<double> agreement;
    /// The exchange's vector dimension (the agreement vector is sent padded to it); >= the
    /// agreement's size when there are agreement rounds.
    int agreement_dim = 0;
    /// At most this many rounds between two checkpoints (0 = no cap): with a long epoch (large
    /// N / B) the checkpoints come inside epochs, so that what a restart must replay, and thus
    /// what every neighbour keeps for it, does not grow with the dataset.
    std::int64_t checkpoint_max_rounds = 0;
    /// The stopping rule (algorithm.tolerance; 0 = off; docs/algorithm.md, "Stopping with no
    /// centre"). At an epoch end with no vote in progress, every agent measures its relative
    /// change (|theta(e) - theta(e-1)| / |theta(e)|) and disagreement (the largest |theta(phi_n)
    /// - theta(phi_k)| / |theta(phi_k)| over its neighbours n, of the epoch's last round), and
    /// the network takes their maxima in vote_rounds rounds, carried in kVoteEntries extra
    /// entries of every combine vector (a maximum does not round: every agent holds the same
    /// bits). When both are <= tolerance, the run ends at the end of the epoch in which the vote
    /// ends; else the next vote starts at the next epoch end. The exchange's dimension is then
    /// the algorithm's + kVoteEntries. Votes start from the end of epoch 1.
    double tolerance = 0.0;
    /// Rounds a vote takes: the graph's diameter (0 for a single agent: it decides at once).
    std::int32_t vote_rounds = 0;
  };

  /// REQUIRES: schedule.runs >= 1, every factory product has schedule.iterations iterations per
  /// epoch; `exchange` outlives the runner. Throws InvalidArgument for an empty schedule.
  AgentRunner(int agent, RoundSchedule schedule, Factory factory, NeighbourExchange& exchange, Options options);
  AgentRunner(int agent, RoundSchedule schedule, Factory factory, NeighbourExchange& exchange)
      : AgentRunner(agent, schedule, std::move(factory), exchange, Options{}) {}
  AgentRunner(const AgentRunner&) = delete;
  AgentRunner& operator=(const AgentRunner&) = delete;
  /// Movable, so that a simulator can keep its runners in one contiguous array (nothing may hold
  /// a pointer to a runner that is moved).
  AgentRunner(AgentRunner&&) = default;

  /// Observers are called in the order added; they must outlive the runner's stepping.
  void add_observer(RunnerObserver& observer) { observers_.push_back(&observer); }

  /// Continues from `p` instead of round 0. Only before the first step. Builds the run's algorithm
  /// and restores its state at once (so tag() is the saved round); a bad state throws StateError.
  void resume(RunnerPosition p);

  /// Drives the session to its end on the calling thread. REQUIRES a blocking exchange (one that
  /// never returns kPending). `stop` is checked between rounds; the exchange, which holds the same
  /// token, wakes its own waits.
  RunnerOutcome run(const StopToken& stop = {});

  /// Does the next thing the phase calls for (one barrier attempt, one send, or one receive).
  /// Returns kRunning while the session goes on; pending() then says whether the exchange had to
  /// defer. For drivers that interleave several runners on one thread.
  RunnerOutcome step();

  /// The two halves of a round, for lockstep drivers (all sends of a round, then all receives).
  /// send() REQUIRES phase() == kSend; receive() REQUIRES phase() == kReceive.
  RunnerOutcome send();
  RunnerOutcome receive();
  /// The rest of the current epoch for `n` runners in lockstep: each round, every send() and
  /// then every receive(), in array order, exactly as calling them one by one would (the same
  /// calls on the algorithms, the same bits), with the algorithms and neighbour lists gathered
  /// once per epoch instead of read from each runner twice per round. REQUIRES every runner in
  /// kSend at the same tag, over a lockstep exchange (NeighbourExchange::lockstep() with a
  /// list), without Options::refuse_non_finite and without a checkpoint due inside the epoch;
  /// throws InvalidArgument otherwise. Stops at the first runner whose combine diverges, as the
  /// one-by-one loop would, and returns its index (n when none did).
  static std::size_t lockstep_epoch(AgentRunner* runners, std::size_t n);

  RunnerPhase phase() const { return phase_; }
  RunnerOutcome outcome() const { return outcome_; }
  bool pending() const { return pending_; }
  int agent() const { return agent_; }
  const RoundSchedule& schedule() const { return schedule_; }
  /// The round in progress (kSend/kReceive) or the next one; the one-past-the-end tag when done.
  const IterationTag& tag() const { return tag_; }
  std::uint32_t run_index() const { return tag_.run; }
  /// The current run's algorithm, or the last run's once every run is done; null before the
  /// first run starts, and when the session resumed with every run already done.
  const AgentAlgorithm* algorithm() const { return algp_; }
  /// True when the current run was restored from a position rather than started at epoch 0.
  bool resumed() const { return resumed_run_; }
  /// Where the session stands. REQUIRES phase() != kReceive (between rounds).
  RunnerPosition position() const;
  /// What the exchange returned when it ended the session (kOk otherwise).
  ExchangeStatus exchange_status() const { return exchange_status_; }
  /// The agent's own agreement entries, then the running minimum while the rounds go on, and
  /// what they agreed on once they end (empty without Options::agreement).
  const std::vector<double>& agreed() const { return agreed_; }
  /// The divergence that ended the session, if any.
  const std::optional<DivergenceError>& divergence() const { return divergence_; }
  /// Rounds this runner completed since it started (rounds before a resume position not counted).
  std::int64_t rounds_done() const;
  /// The last decided vote (Options::tolerance), for observers.
  const VoteResult& last_vote() const { return last_vote_; }
  /// The current vote's state (in flight or not).
  const VoteState& vote() const { return vote_; }

 private:
  // The rare paths of send() and receive(), out of line so that the inline hot path is a few
  // compares and the algorithm's and exchange's calls.
  [[noreturn, gnu::cold, gnu::noinline]] void out_of_turn(const char* what) const;
  [[gnu::cold, gnu::noinline]] RunnerOutcome refuse_non_finite();
  [[gnu::noinline]] RunnerOutcome not_collected(ExchangeStatus s);
  [[gnu::cold, gnu::noinline]] RunnerOutcome combine_diverged(const DivergenceError& e);
  // The stopping rule's parts of a round (Options::tolerance), out of line.
  [[gnu::noinline]] void vote_send(const std::vector<double>& phi);
  [[gnu::noinline]] void vote_receive(const std::vector<const double*>& nbr);
  void vote_start();
  void vote_reset();
  RunnerOutcome start_barrier();
  RunnerOutcome agree_send();
  RunnerOutcome agree_receive();
  RunnerOutcome finish_barrier();
  void build_run(std::uint32_t run, const std::vector<std::uint8_t>& state);
  void begin_run();
  RunnerOutcome end_epoch();
  RunnerOutcome end_run();
  /// next_checkpoint_ for the epoch of tag_: the iteration inside it at which a checkpoint is
  /// due, or iterations_ when none is (an epoch end's own is end_epoch's).
  void plan_checkpoint();
  [[gnu::noinline]] RunnerOutcome checkpoint_inside_epoch();
  RunnerOutcome fail(ExchangeStatus s);
  RunnerOutcome diverged(const DivergenceError& e);
  template <typename F>
  void notify(F f) {
    for (RunnerObserver* o : observers_) f(*o);
  }

  // Touched every round: kept together at the front (one cache line), since the simulator
  // steps a hundred runners per round and each one's state must stay in L1 beside its agent's.
  AgentAlgorithm* algp_ = nullptr;  ///< alg_.get()
  NeighbourExchange::Lockstep lockstep_;  ///< the exchange's zero-copy view, if it has one
  IterationTag tag_;
  std::int32_t iterations_ = 1;  ///< schedule_.iterations
  std::int32_t next_checkpoint_ = INT32_MAX;  ///< see plan_checkpoint
  RunnerPhase phase_ = RunnerPhase::kStarting;
  bool pending_ = false;
  bool refuse_non_finite_ = false;

  NeighbourExchange* exchange_;
  int agent_;
  RoundSchedule schedule_;
  Factory factory_;
  Options options_;
  std::vector<RunnerObserver*> observers_;
  std::unique_ptr<AgentAlgorithm> alg_;
  RunnerPosition resume_;
  RunnerOutcome outcome_ = RunnerOutcome::kRunning;
  ExchangeStatus exchange_status_ = ExchangeStatus::kOk;
  std::optional<DivergenceError> divergence_;
  bool resumed_run_ = false;
  bool between_runs_ = false;
  std::int64_t first_round_ = -1;  ///< the round the session started computing at
  bool prebuilt_ = false;          ///< resume() built and restored the first run's algorithm
  bool stepped_ = false;           ///< the start barrier was attempted (resume() is then refused)
  std::vector<double> agreed_;     ///< the running minimum, then (once the rounds end) the agreed one
  std::vector<double> agree_out_;  ///< the vector of the agreement round in progress (exchange dimension)
  bool agreement_done_ = false;
  std::int64_t checkpoint_interval_ = 0;  ///< checkpoint_interval_rounds() of the options
  // The stopping rule (Options::tolerance).
  bool voting_ = false;
  std::vector<double> vote_out_;  ///< phi and the vote entries: what is published
  VoteState vote_;
  double own_agree_ = 0.0;        ///< this agent's disagreement in the epoch's last round
  VoteResult last_vote_;
};

/// The rounds from one checkpoint to the next inside a run: `every_epochs` epochs of J rounds,
/// at most `max_rounds` when that is > 0 (and `max_rounds` alone when every_epochs is 0); 0 =
/// at run ends only. A restart resumes at most a few such intervals back (docs/dds.md, "Bounds"),
/// so it also sets the rounds that neighbours keep for replays.
std::int64_t checkpoint_interval_rounds(std::int64_t every_epochs, std::int32_t J, std::int64_t max_rounds);

inline RunnerOutcome AgentRunner::send() {
  if (phase_ != RunnerPhase::kSend) out_of_turn("send()");
  const std::vector<double>& phi = algp_->local_step();
  if (refuse_non_finite_) {
    for (double v : phi)
      if (!(v - v == 0.0)) return refuse_non_finite();  // NaN or infinite
  }
  if (voting_) {
    vote_send(phi);
    phase_ = RunnerPhase::kReceive;
    return RunnerOutcome::kRunning;
  }
  // A lockstep exchange needs the call only when the buffer changed (in practice: once).
  if (lockstep_.slot == nullptr || *lockstep_.slot != phi.data()) exchange_->publish(tag_, phi);
  phase_ = RunnerPhase::kReceive;
  return RunnerOutcome::kRunning;
}

inline RunnerOutcome AgentRunner::receive() {
  if (phase_ != RunnerPhase::kReceive) out_of_turn("receive()");
  const std::vector<const double*>* nbr = lockstep_.list;
  if (nbr == nullptr) {
    const ExchangeStatus s = exchange_->collect(tag_, nbr);
    if (s != ExchangeStatus::kOk) return not_collected(s);
  }
  if (voting_) vote_receive(*nbr);
  try {
    algp_->combine(*nbr);
  } catch (const DivergenceError& e) {
    return combine_diverged(e);
  }
  phase_ = RunnerPhase::kSend;
  if (++tag_.iteration < iterations_)
    return tag_.iteration != next_checkpoint_ ? RunnerOutcome::kRunning : checkpoint_inside_epoch();
  return end_epoch();
}

}  // namespace fdpe::core
