#pragma once
// The transport seam. An agent publishes its vector for one (run, epoch, iteration) and then
// collects its neighbours' vectors for the same tag. sim::LockstepNetwork implements it in
// memory for the simulator, net::MemoryNetwork in memory with injected faults for tests, and
// dds::DdsNeighbourExchange over Fast DDS. Pure interface: no I/O here.
#include <cstdint>
#include <string>
#include <vector>

namespace fdpe::core {

/// Identifies one exchange round. `run` numbers the algorithm runs of one swarm session.
struct IterationTag {
  std::uint32_t run = 0;
  std::int64_t epoch = 0;
  std::int32_t iteration = 0;
  bool operator==(const IterationTag& o) const {
    return run == o.run && epoch == o.epoch && iteration == o.iteration;
  }
  bool operator!=(const IterationTag& o) const { return !(*this == o); }
  /// Strict order: run, then epoch, then iteration.
  bool operator<(const IterationTag& o) const {
    if (run != o.run) return run < o.run;
    if (epoch != o.epoch) return epoch < o.epoch;
    return iteration < o.iteration;
  }
  std::string str() const {
    return "run " + std::to_string(run) + " epoch " + std::to_string(epoch) + " iteration " +
           std::to_string(iteration);
  }
};

/// The rounds of one session: `agreement` agreement rounds (tags {run 0, epoch -1, iteration i},
/// AgentRunner::Options::agreement), then `runs` algorithm runs of up to `epochs` epochs of
/// `iterations` rounds each. A run may end early (algorithm.tolerance: the agents vote to stop,
/// and every agent learns the same decision at the same round): its epochs are then
/// `run_epochs[run]`. Rounds are numbered 0..rounds()-1 in tag order, densely (a run that ended
/// early leaves no gap), so that windows and retention are plain integer ranges. Every agent of a
/// swarm has the same schedule: the config fixes it, and the stops are decided identically.
struct RoundSchedule {
  RoundSchedule() = default;
  RoundSchedule(std::uint32_t runs_, std::int64_t epochs_, std::int32_t iterations_, std::int32_t agreement_ = 0)
      : runs(runs_), epochs(epochs_), iterations(iterations_), agreement(agreement_) {}
  std::uint32_t runs = 1;
  std::int64_t epochs = 1;      ///< the cap of every run (algorithm.epochs)
  std::int32_t iterations = 1;  ///< J
  std::int32_t agreement = 0;   ///< agreement rounds before run 0 (0: none)
  /// Per run, its epochs when it ended (or will end) before the cap; empty = every run runs to
  /// the cap. Set through end_run_at().
  std::vector<std::int64_t> run_epochs;

  /// The epochs run `run` has (the cap, unless it stops early).
  std::int64_t epochs_of(std::uint32_t run) const {
    return run < run_epochs.size() ? run_epochs[run] : epochs;
  }
  /// Run `run` ends after `e` epochs (1 <= e <= the cap; only ever shortens a run).
  void end_run_at(std::uint32_t run, std::int64_t e) {
    if (run_epochs.size() < runs) run_epochs.resize(runs, epochs);
    if (run < runs && e >= 1 && e < run_epochs[run]) run_epochs[run] = e;
  }
  std::int64_t rounds() const {
    if (run_epochs.empty()) return agreement + static_cast<std::int64_t>(runs) * epochs * iterations;
    std::int64_t n = agreement;
    for (std::uint32_t r = 0; r < runs; ++r) n += epochs_of(r) * iterations;
    return n;
  }
  std::int64_t rounds_per_run() const { return epochs * iterations; }
  /// True when t names a round of this schedule.
  bool contains(const IterationTag& t) const {
    if (t.epoch == -1) return t.run == 0 && t.iteration >= 0 && t.iteration < agreement;
    return t.run < runs && t.epoch >= 0 && t.epoch < epochs_of(t.run) && t.iteration >= 0 && t.iteration < iterations;
  }
  /// The round number of t. REQUIRES contains(t).
  std::int64_t index(const IterationTag& t) const {
    if (t.epoch == -1) return t.iteration;
    if (run_epochs.empty())
      return agreement + (static_cast<std::int64_t>(t.run) * epochs + t.epoch) * iterations + t.iteration;
    std::int64_t base = agreement;
    for (std::uint32_t r = 0; r < t.run; ++r) base += epochs_of(r) * iterations;
    return base + t.epoch * iterations + t.iteration;
  }
  /// The tag of round `index`. REQUIRES 0 <= index <= rounds() (rounds() gives the tag one past
  /// the end: run == runs, epoch 0, iteration 0).
  IterationTag tag(std::int64_t index) const {
    IterationTag t;
    if (index < agreement) {
      t.epoch = -1;
      t.iteration = static_cast<std::int32_t>(index);
      return t;
    }
    index -= agreement;
    if (run_epochs.empty()) {
      const std::int64_t per_run = rounds_per_run();
      t.run = static_cast<std::uint32_t>(index / per_run);
      const std::int64_t in_run = index % per_run;
      t.epoch = in_run / iterations;
      t.iteration = static_cast<std::int32_t>(in_run % iterations);
      return t;
    }
    std::uint32_t r = 0;
    while (r < runs && index >= epochs_of(r) * iterations) index -= epochs_of(r++) * iterations;
    t.run = r;
    if (r == runs) return t;  // one past the end
    t.epoch = index / iterations;
    t.iteration = static_cast<std::int32_t>(index % iterations);
    return t;
  }
};

enum class ExchangeStatus {
  kOk,        ///< every neighbour's vector for the tag is in (or the barrier is passed)
  kPending,   ///< not yet, and this exchange does not block: call again later (in-memory exchanges)
  kTimeout,   ///< the wait exceeded its limit
  kStopped,   ///< a stop was requested
  kPeerLost,  ///< a neighbour is gone for good (lost for longer than the rejoin timeout, or failed)
  kFailed,    ///< the exchange refuses to go on: a replayed vector differs from the one received
              ///< before (integrity), or a neighbour runs another configuration
};

const char* to_string(ExchangeStatus s);

/// One agent's endpoint of the exchange. Not thread-safe: one agent thread drives it.
///
/// A session is: start(resume) once, then for every round publish(tag, phi) and collect(tag),
/// in round order, then finish(). Blocking exchanges (DDS) wait inside these calls and never
/// return kPending; non-blocking ones (in memory, driven by one thread) return kPending and are
/// called again with the same arguments.
class NeighbourExchange {
 public:
  virtual ~NeighbourExchange() = default;
  /// The neighbours whose vectors collect() returns, ascending.
  virtual const std::vector<int>& neighbours() const = 0;
  /// Start barrier: the session begins (or resumes after a restart) at round `resume` (a tag of
  /// the schedule, or the one-past-the-end tag when every round is done). Returns kOk once the
  /// neighbours are known to be there. The default is a perfect network: always kOk.
  virtual ExchangeStatus start(const IterationTag& /*resume*/) { return ExchangeStatus::kOk; }
  /// Sends this agent's vector for `tag` to every neighbour. phi has the exchange's dimension.
  virtual void publish(const IterationTag& tag, const std::vector<double>& phi) = 0;
  /// Waits until the vector of every neighbour for exactly `tag` is in, then points `out` at a
  /// list holding neighbours()[i]'s vector at position i. The list and the vectors stay valid
  /// until the next call on this exchange. Vectors of later rounds that arrive early are kept
  /// for their round; older and duplicate ones are dropped.
  virtual ExchangeStatus collect(const IterationTag& tag, const std::vector<const double*>*& out) = 0;
  /// End barrier: this agent has computed every round. Returns kOk once no neighbour can need
  /// anything more from it. The default is a perfect network: always kOk.
  virtual ExchangeStatus finish() { return ExchangeStatus::kOk; }
  /// This agent stops for good for a reason of its own (it diverged): tells the neighbours not to
  /// wait for it. Failures the exchange itself reported are announced already.
  virtual void abandon() {}
  /// The agents decided that run `run` ends after `epochs` epochs, before its cap (a vote,
  /// algorithm.tolerance): the rounds after it are numbered from there (RoundSchedule::
  /// end_run_at). Called by the driver the moment it knows, which every agent does at the same
  /// round. Exchanges that number rounds must follow; the default (a perfect network) ignores it.
  virtual void end_run_at(std::uint32_t /*run*/, std::int64_t /*epochs*/) {}

  /// A zero-copy lockstep exchange (the simulator's) can let its driver skip the calls of a round:
  /// publishing the buffer it published last time changes nothing, and collect() would return
  /// `list` with kOk. `slot` holds the buffer last published (publish() must still be called when
  /// the buffer changes). Null (the default) for every exchange that must see each call.
  struct Lockstep {
    const double* const* slot = nullptr;
    const std::vector<const double*>* list = nullptr;
  };
  virtual Lockstep lockstep() const { return {}; }
};

}  // namespace fdpe::core
