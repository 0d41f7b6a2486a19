#include "fdpe/agent/observers.hpp"

#include <pthread.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cmath>
#include <condition_variable>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>
#include <utility>

#include "fdpe/report/report.hpp"
#include "fdpe/runtime/log.hpp"

namespace fdpe::agent {

namespace {

using Clock = std::chrono::steady_clock;

std::vector<double> theta_of(const core::AgentRunner& r) {
  const auto t = r.algorithm()->theta();
  return {t.data(), t.data() + t.size()};
}

double sq_dist(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.empty()) return std::nan("");
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return s;
}

nlohmann::json hexes(const std::vector<double>& v) {
  nlohmann::json a = nlohmann::json::array();
  for (double d : v) a.push_back(report::double_hex(d));
  return a;
}

}  // namespace

// ---- ResultsRecorder ------------------------------------------------------------------------

ResultsRecorder::ResultsRecorder(const std::vector<config::RunConfig>& runs) {
  for (const auto& r : runs) {
    report::AgentRunResult rr;
    rr.name = r.name;
    rr.kind = r.kind;
    runs_.push_back(std::move(rr));
  }
}

void ResultsRecorder::restore(std::vector<report::AgentRunResult> runs) {
  for (std::size_t i = 0; i < runs.size() && i < runs_.size(); ++i) runs_[i] = std::move(runs[i]);
}

void ResultsRecorder::on_run_start(const core::AgentRunner& r) {
  current_ = r.run_index();
  auto& rec = runs_.at(current_);
  if (!r.resumed()) {
    rec.theta_per_epoch.clear();
    record(current_, theta_of(r));
    rec.diverged = false;
    rec.error.clear();
    rec.seconds = 0.0;
    rec.iterations = 0;
    rec.stopped_epoch = -1;
    rec.last_change = rec.last_agree = std::nan("");
  }
  since_ = Clock::now();
}

void ResultsRecorder::on_epoch_end(const core::AgentRunner& r) {
  auto& rec = runs_.at(r.run_index());
  record(r.run_index(), theta_of(r));
  rec.iterations += r.schedule().iterations;
}

void ResultsRecorder::record(std::uint32_t run, std::vector<double> theta) {
  auto& list = runs_.at(run).theta_per_epoch;
  if (journal_ != nullptr) journal_->append(run, static_cast<std::uint32_t>(list.size()), theta);
  list.push_back(std::move(theta));
}

void ResultsRecorder::on_run_end(const core::AgentRunner& r) {
  auto& rec = runs_.at(r.run_index());
  if (r.divergence()) {
    rec.diverged = true;
    rec.error = r.divergence()->what();
    record(r.run_index(), theta_of(r));
  }
  if (since_) rec.seconds += std::chrono::duration<double>(Clock::now() - *since_).count();
  since_.reset();
}

void ResultsRecorder::on_vote(const core::AgentRunner& r) {
  auto& rec = runs_.at(r.last_vote().run);
  rec.last_change = r.last_vote().change;
  rec.last_agree = r.last_vote().agree;
  if (r.last_vote().stop) rec.stopped_epoch = r.last_vote().stop_epochs;
}

std::vector<report::AgentRunResult> ResultsRecorder::snapshot() const {
  auto out = runs_;
  if (since_) out.at(current_).seconds += std::chrono::duration<double>(Clock::now() - *since_).count();
  return out;
}

std::vector<report::AgentRunResult> ResultsRecorder::summary(std::vector<std::uint64_t>* recorded) const {
  std::vector<report::AgentRunResult> out;
  out.reserve(runs_.size());
  recorded->clear();
  for (const auto& r : runs_) {
    report::AgentRunResult s;
    s.name = r.name;
    s.kind = r.kind;
    s.diverged = r.diverged;
    s.error = r.error;
    s.seconds = r.seconds;
    s.iterations = r.iterations;
    s.stopped_epoch = r.stopped_epoch;
    s.last_change = r.last_change;
    s.last_agree = r.last_agree;
    out.push_back(std::move(s));
    recorded->push_back(r.theta_per_epoch.size());
  }
  if (since_) out.at(current_).seconds += std::chrono::duration<double>(Clock::now() - *since_).count();
  return out;
}

// ---- Checkpointer ---------------------------------------------------------------------------

void Checkpointer::on_checkpoint_due(const core::AgentRunner& r) {
  writer_.submit(build_(r));
  if (r.run_index() >= r.schedule().runs) writer_.flush();  // every run computed: before FINISHED
}

// ---- EpochLogger ----------------------------------------------------------------------------

EpochLogger::EpochLogger(const std::vector<config::RunConfig>& runs, std::function<std::optional<References>()> references,
                         std::chrono::steady_clock::duration min_period)
    : runs_(runs), source_(std::move(references)), period_(min_period), sq_error_(std::nan("")), sq_emp_error_(std::nan("")) {}

void EpochLogger::on_run_start(const core::AgentRunner& r) {
  const auto& run = runs_.at(r.run_index());
  nlohmann::json f = {{"run", run.name},
                      {"algorithm", core::to_string(run.kind)},
                      {"epochs", r.schedule().epochs},
                      {"run_index", r.run_index()},
                      {"runs", r.schedule().runs}};
  if (r.resumed()) f["resumed_at"] = {{"epoch", r.tag().epoch}, {"iteration", r.tag().iteration}};
  runtime::log_info("run_start", f);
  last_ = Clock::now();
  iterations_ = 0;
  logged_in_run_ = false;
  first_iteration_ = r.resumed() ? r.tag().iteration : 0;
}

void EpochLogger::on_epoch_end(const core::AgentRunner& r) {
  iterations_ += r.schedule().iterations - first_iteration_;
  first_iteration_ = 0;
  const auto now = Clock::now();
  // The run's last epoch: its cap, or the one the stopping rule ends it at.
  const std::int64_t epoch = r.tag().run == r.run_index() ? r.tag().epoch : r.schedule().epochs_of(r.run_index());
  const bool last = r.tag().run != r.run_index() || epoch >= r.schedule().epochs_of(r.run_index());
  if (logged_in_run_ && !last && !vote_ && now - last_ < period_) return;
  logged_in_run_ = true;
  if (!refs_ && source_) refs_ = source_();
  const double dt = std::chrono::duration<double>(now - last_).count();
  last_ = now;
  const std::vector<double> theta = theta_of(r);
  nlohmann::json line = {{"run", runs_.at(r.run_index()).name},
                         {"epoch", epoch},
                         {"theta", theta},
                         {"iterations_per_s", dt > 0 ? static_cast<double>(iterations_) / dt : 0.0},
                         // E and the run's index on every line: a monitor that starts reading in
                         // the middle (journalctl -f, docker logs --tail) has no run_start line.
                         {"epochs", r.schedule().epochs},
                         {"run_index", r.run_index()}};
  if (refs_) {
    sq_error_ = sq_dist(theta, refs_->theta_o);
    sq_emp_error_ = sq_dist(theta, refs_->theta_emp);
    line["sq_error"] = sq_error_;
    line["sq_emp_error"] = sq_emp_error_;
  }
  if (vote_) {
    // What the agents can measure without a reference: the network's largest relative change
    // over an epoch and its largest relative disagreement, at the last vote.
    line["change"] = vote_->change;
    line["disagreement"] = vote_->agree;
    line["vote_epoch"] = vote_->epoch;
    vote_.reset();
  }
  runtime::log_info("epoch", line);
  iterations_ = 0;
}

void EpochLogger::on_vote(const core::AgentRunner& r) {
  vote_ = r.last_vote();
  const core::VoteResult& v = *vote_;
  if (v.stop)
    runtime::log_info("run_stopping", {{"run", runs_.at(v.run).name},
                                       {"vote_epoch", v.epoch},
                                       {"change", v.change},
                                       {"disagreement", v.agree},
                                       {"ends_after_epochs", v.stop_epochs},
                                       {"epochs_cap", r.schedule().epochs}});
}

void EpochLogger::on_run_end(const core::AgentRunner& r) {
  const auto& run = runs_.at(r.run_index());
  const std::vector<double> theta = theta_of(r);
  if (r.divergence()) {
    runtime::log_error("diverged", {{"run", run.name}, {"epoch", r.divergence()->epoch()}, {"error", r.divergence()->what()}});
    return;
  }
  runtime::log_info("run_end", {{"run", run.name},
                                {"epochs", r.schedule().epochs_of(r.run_index())},
                                {"final_theta", theta},
                                {"final_theta_hex", hexes(theta)}});
}

// ---- CheckpointWriter ---------------------------------------------------------------------

struct CheckpointWriter::Impl {
  AgentState& state;
  std::mutex mu;
  std::condition_variable cv;
  std::optional<AgentCheckpoint> next;  ///< handed over, not yet taken by the thread
  bool busy = false;                    ///< the thread is writing
  bool quit = false;
  std::string error;                    ///< the last write's failure, until reported
  std::uint64_t written = 0, generation = 0;
  double seconds = 0.0, wait_seconds = 0.0;
  net::PeerProtocol::State spare;       ///< the last written checkpoint's exchange state, to reuse
  std::thread thread;

  explicit Impl(AgentState& s) : state(s) {
    thread = std::thread([this] { loop(); });
  }
  void loop() {
    background();
    std::unique_lock<std::mutex> lk(mu);
    for (;;) {
      cv.wait(lk, [&] { return quit || next.has_value(); });
      if (!next) return;  // quit with nothing pending
      AgentCheckpoint c = std::move(*next);
      next.reset();
      busy = true;
      lk.unlock();
      const auto t0 = Clock::now();
      std::string failure;
      std::uint64_t gen = 0;
      try {
        gen = state.save_checkpoint(c);
      } catch (const std::exception& e) {
        failure = e.what();
      }
      const double dt = std::chrono::duration<double>(Clock::now() - t0).count();
      runtime::log_debug("checkpoint", {{"generation", gen}, {"run", c.position.run}, {"ms", dt * 1e3}});
      lk.lock();
      busy = false;
      spare = std::move(c.exchange);  // its vectors' storage serves the next checkpoint
      seconds += dt;
      if (failure.empty()) {
        ++written;
        generation = gen;
      } else {
        error = failure;
      }
      cv.notify_all();
    }
  }
  /// The writer yields the CPU to the agent's own threads and its neighbours': on a host with
  /// fewer cores than busy threads, a write that preempts a thread in the lockstep round delays
  /// the whole round. A lower weight (nice 10), not SCHED_IDLE: on a saturated host an idle-class
  /// thread could starve, and the agent waits for its previous write at the next checkpoint.
  static void background() {
    pthread_setname_np(pthread_self(), "fdpe-checkpoint");
    (void)setpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)), 10);  // best effort
  }
  /// REQUIRES lk holds mu. Waits until nothing is pending or being written; rethrows a failure.
  void drain(std::unique_lock<std::mutex>& lk) {
    const auto t0 = Clock::now();
    cv.wait(lk, [&] { return !busy && !next.has_value(); });
    wait_seconds += std::chrono::duration<double>(Clock::now() - t0).count();
    if (!error.empty()) {
      const std::string e = error;
      error.clear();
      throw std::runtime_error("checkpoint write failed: " + e);
    }
  }
};

CheckpointWriter::CheckpointWriter(AgentState& state) : impl_(std::make_unique<Impl>(state)) {}

CheckpointWriter::~CheckpointWriter() {
  {
    std::unique_lock<std::mutex> lk(impl_->mu);
    impl_->cv.wait(lk, [&] { return !impl_->busy && !impl_->next.has_value(); });
    impl_->quit = true;
  }
  impl_->cv.notify_all();
  impl_->thread.join();
}

void CheckpointWriter::submit(AgentCheckpoint c) {
  std::unique_lock<std::mutex> lk(impl_->mu);
  impl_->drain(lk);
  impl_->next = std::move(c);
  impl_->cv.notify_all();
}

void CheckpointWriter::flush() {
  std::unique_lock<std::mutex> lk(impl_->mu);
  impl_->drain(lk);
}

net::PeerProtocol::State CheckpointWriter::take_spare() {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return std::exchange(impl_->spare, net::PeerProtocol::State{});
}

std::uint64_t CheckpointWriter::written() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->written;
}
std::uint64_t CheckpointWriter::last_generation() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->generation;
}
double CheckpointWriter::seconds() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->seconds;
}
double CheckpointWriter::wait_seconds() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->wait_seconds;
}

}  // namespace fdpe::agent
