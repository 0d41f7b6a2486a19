#pragma once
// The observers fdpe-agent connects to its AgentRunner: results, JSON epoch logs, DDS status and
// checkpoints. Each does the I/O of one concern, so that the runner's loop does none. They run
// on the agent thread, between rounds.
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/agent/state.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/agent/references.hpp"

namespace fdpe::agent {

/// The references an agent compares its theta with (from the data generator), when known.

/// Records every run's theta per epoch, divergence, time and rounds.
class ResultsRecorder final : public core::RunnerObserver {
 public:
  explicit ResultsRecorder(const std::vector<config::RunConfig>& runs);
  /// Continues from a checkpoint's records (their thetas replayed from the journal).
  void restore(std::vector<report::AgentRunResult> runs);
  /// Appends every theta recorded from now on to `journal` (null: none).
  void set_journal(ResultsJournal* journal) { journal_ = journal; }
  void on_run_start(const core::AgentRunner& r) override;
  void on_epoch_end(const core::AgentRunner& r) override;
  void on_run_end(const core::AgentRunner& r) override;
  void on_vote(const core::AgentRunner& r) override;
  /// The records so far; the running run's seconds include the time until now.
  std::vector<report::AgentRunResult> snapshot() const;
  /// What a checkpoint stores: snapshot() without the thetas (they are in the journal), and
  /// each run's theta count in *recorded.
  std::vector<report::AgentRunResult> summary(std::vector<std::uint64_t>* recorded) const;

 private:
  void record(std::uint32_t run, std::vector<double> theta);
  std::vector<report::AgentRunResult> runs_;
  std::optional<std::chrono::steady_clock::time_point> since_;  ///< the running run's clock
  std::uint32_t current_ = 0;
  ResultsJournal* journal_ = nullptr;
};

/// Logs run_start, "epoch" lines (theta, iterations/s, errors once the references are known),
/// run_end and diverged, as JSON lines (docs/operations.md). An epoch line is written at most every
/// `min_period` (agent.epoch_log_interval_s), besides a run's first and last epoch and an epoch
/// with a decided vote: at K=2 an epoch lasts about 2 ms, and a line per epoch cost the lockstep
/// round a measurable share (docs/benchmarks.md). A line's iterations_per_s covers the epochs
/// since the previous line.
class EpochLogger final : public core::RunnerObserver {
 public:
  static constexpr std::chrono::milliseconds kDefaultPeriod{250};
  /// `references` is asked at every logged epoch end until it returns a value.
  EpochLogger(const std::vector<config::RunConfig>& runs, std::function<std::optional<References>()> references,
              std::chrono::steady_clock::duration min_period = kDefaultPeriod);
  void on_run_start(const core::AgentRunner& r) override;
  void on_epoch_end(const core::AgentRunner& r) override;
  void on_run_end(const core::AgentRunner& r) override;
  /// A decided vote: its values go on the next epoch line; a stop is logged as run_stopping.
  void on_vote(const core::AgentRunner& r) override;
  /// Squared distances of the last logged theta to the references (NaN until they are known).
  double sq_error() const { return sq_error_; }
  double sq_emp_error() const { return sq_emp_error_; }

 private:
  std::vector<config::RunConfig> runs_;
  std::function<std::optional<References>()> source_;
  std::optional<References> refs_;
  std::chrono::steady_clock::duration period_;
  std::chrono::steady_clock::time_point last_;  ///< of the last epoch line (or the run's start)
  std::int64_t iterations_ = 0;  ///< computed since last_
  bool logged_in_run_ = false;   ///< an epoch line of the running run was written
  int first_iteration_ = 0;  ///< where the epoch in progress started: > 0 after a resume inside it
  double sq_error_, sq_emp_error_;
  std::optional<core::VoteResult> vote_;  ///< decided since the last epoch line
};

/// Publishes the agent's status at every state change, and at epoch ends at most every
/// `min_period` (always at a run's last epoch). A status is a reliable DDS sample to every
/// listener (fdpe-swarm, the data generator, a monitor) and an sd_notify STATUS line: at K=2 an
/// epoch lasts about 2 ms, and one per epoch cost the lockstep round a measurable share of the
/// host's two cores (docs/benchmarks.md). The JSON epoch lines in the log stay one per epoch.
class StatusReporter final : public core::RunnerObserver {
 public:
  /// `publish(state, runner)` sends one status; runner is null outside a run.
  using Publish = std::function<void(const std::string& state, const core::AgentRunner* runner)>;
  static constexpr std::chrono::milliseconds kDefaultPeriod{100};
  explicit StatusReporter(Publish publish, std::chrono::steady_clock::duration min_period = kDefaultPeriod)
      : publish_(std::move(publish)), period_(min_period) {}
  void on_start(const core::AgentRunner& r) override { send("running", r); }
  void on_run_start(const core::AgentRunner& r) override { send("running", r); }
  void on_epoch_end(const core::AgentRunner& r) override {
    if (r.tag().epoch >= r.schedule().epochs || std::chrono::steady_clock::now() - last_ >= period_) send("running", r);
  }
  void on_finish(const core::AgentRunner& r) override { send("finished", r); }

 private:
  void send(const char* state, const core::AgentRunner& r) {
    last_ = std::chrono::steady_clock::now();
    publish_(state, &r);
  }
  Publish publish_;
  std::chrono::steady_clock::duration period_;
  std::chrono::steady_clock::time_point last_{};
};

/// Writes checkpoints on a thread of its own, so that the agent does not wait for the disk
/// (fsync) at every epoch end while its neighbours wait for it. At most one write is in flight:
/// submit() first waits for the previous one to be durable. So after a crash the newest durable
/// checkpoint is at most two intervals old (one being written, one before it), which the
/// neighbours' retention covers (dds.md, "Bounds").
///
/// Thread safety: submit(), flush() and the getters from one thread (the agent's); the writes
/// run on the writer thread, which alone uses `state` between submit() and flush().
class CheckpointWriter {
 public:
  explicit CheckpointWriter(AgentState& state);
  /// Flushes (waits for the write in flight) and stops the thread; never throws.
  ~CheckpointWriter();
  CheckpointWriter(const CheckpointWriter&) = delete;
  CheckpointWriter& operator=(const CheckpointWriter&) = delete;
  /// Hands `c` to the writer thread, after the previous write completed. Rethrows (as
  /// std::runtime_error) a failure of the previous write.
  void submit(AgentCheckpoint c);
  /// Waits until everything submitted is durable; rethrows a write failure.
  void flush();
  /// The exchange state of the last checkpoint written, for the next checkpoint to save into
  /// (DdsNeighbourExchange::save(State&)); empty while a write is in flight or none was written.
  net::PeerProtocol::State take_spare();
  std::uint64_t written() const;
  std::uint64_t last_generation() const;
  double seconds() const;       ///< total time the writer spent writing
  double wait_seconds() const;  ///< total time the agent waited for the writer

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Submits a checkpoint whenever the runner says one is due. The session's last one (every run
/// computed) it also waits for: it is durable before the end barrier announces FINISHED, since
/// neighbours may leave on that announcement, and a restart from an older checkpoint would need
/// their vectors.
class Checkpointer final : public core::RunnerObserver {
 public:
  /// `build(runner)` assembles the checkpoint (position, exchange state, results).
  Checkpointer(CheckpointWriter& writer, std::function<AgentCheckpoint(const core::AgentRunner&)> build)
      : writer_(writer), build_(std::move(build)) {}
  void on_checkpoint_due(const core::AgentRunner& r) override;

 private:
  CheckpointWriter& writer_;
  std::function<AgentCheckpoint(const core::AgentRunner&)> build_;
};

}  // namespace fdpe::agent
