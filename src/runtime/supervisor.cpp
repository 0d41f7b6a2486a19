#include "fdpe/runtime/supervisor.hpp"

#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "fdpe/runtime/log.hpp"

namespace fdpe::runtime {

namespace {
using Clock = Supervisor::Clock;

Clock::time_point after_seconds(Clock::time_point t, double s) {
  return t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}
}  // namespace

bool RestartPolicy::restarts(int code, int restarts) const {
  const bool permanent = std::find(permanent_codes.begin(), permanent_codes.end(), code) != permanent_codes.end();
  return on_failure && !permanent && restarts < max_restarts;
}

std::string last_log_line(const std::string& path) {
  std::ifstream f(path);
  std::string line, last;
  while (std::getline(f, line))
    if (!line.empty()) last = line;
  return last;
}

void Supervisor::Observer::on_exited(ChildId, const Child&, Clock::time_point) {}
Supervisor::FailureAction Supervisor::Observer::on_failed(ChildId, const Child&, bool, Clock::time_point) {
  return FailureAction::kApplyPolicy;
}
void Supervisor::Observer::on_restarting(ChildId, const Child&, Clock::time_point) {}
void Supervisor::Observer::on_tick(Clock::time_point) {}
Clock::time_point Supervisor::Observer::next_deadline() const { return Clock::time_point::max(); }

/// Blocks SIGINT/SIGTERM/SIGHUP for the whole process and reads them from a signalfd, so that the
/// supervisor's single thread waits on signals and child exits (pidfds) in one poll().
class Supervisor::SignalFd {
 public:
  SignalFd() {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    sigaddset(&set_, SIGHUP);  // a closed terminal stops the children like Ctrl-C
    pthread_sigmask(SIG_BLOCK, &set_, nullptr);
    fd_ = ::signalfd(-1, &set_, SFD_CLOEXEC | SFD_NONBLOCK);
    if (fd_ < 0) throw std::runtime_error(std::string("signalfd: ") + std::strerror(errno));
  }
  ~SignalFd() { ::close(fd_); }
  SignalFd(const SignalFd&) = delete;
  SignalFd& operator=(const SignalFd&) = delete;
  int fd() const { return fd_; }
  /// The next pending signal, or 0.
  int take() {
    signalfd_siginfo si{};
    return ::read(fd_, &si, sizeof si) == static_cast<ssize_t>(sizeof si) ? static_cast<int>(si.ssi_signo) : 0;
  }

 private:
  sigset_t set_{};
  int fd_ = -1;
};

Supervisor::Supervisor(SupervisorOptions opts) : opts_(std::move(opts)), signals_(std::make_unique<SignalFd>()) {}

Supervisor::~Supervisor() = default;

Supervisor::ChildId Supervisor::add(ChildSpec spec) {
  Entry e;
  e.child.spec = std::move(spec);
  children_.push_back(std::move(e));
  return children_.size() - 1;
}

void Supervisor::add_observer(Observer& o) { observers_.push_back(&o); }

void Supervisor::launch(Entry& e, bool restart) {
  SpawnOptions so = e.child.spec.spawn;
  if (!so.cwd.empty()) std::filesystem::create_directories(so.cwd);
  if (restart) so.append = true;  // one file tells the child's whole story
  e.proc.emplace(Subprocess::spawn(so));
  e.child.running = true;
  e.child.code = -1;
}

void Supervisor::start() {
  try {
    for (auto& e : children_)  // sidecars first: their clients find them at once
      if (e.child.spec.sidecar) launch(e, false);
    for (auto& e : children_)
      if (!e.child.spec.sidecar) launch(e, false);
  } catch (...) {
    // Start-up failed half-way: stop and reap what runs, then report the error.
    std::vector<std::string> names;
    for (auto& e : children_)
      if (e.child.running) {
        e.proc->stop(opts_.stop_timeout_s);
        e.child.running = false;
        names.push_back(e.child.spec.name);
      }
    log_warn("start_failed", {{"stopped", names}});
    throw;
  }
}

void Supervisor::run() {
  while (running_count() > 0) {
    stop_sidecars_when_alone();
    wait_for_event();
    take_signals();
    const auto now = Clock::now();
    escalate_when_due(now);
    reap(now);
    for (Observer* o : observers_) o->on_tick(now);
  }
}

void Supervisor::stop_sidecars_when_alone() {
  int others = 0;
  for (const auto& e : children_) others += e.child.running && !e.child.spec.sidecar ? 1 : 0;
  if (others > 0 || sidecars_stopped_) return;
  sidecars_stopped_ = true;  // the others are done: their sidecars are no longer needed
  for (auto& e : children_)
    if (e.child.running && e.child.spec.sidecar) e.proc->signal(SIGTERM);
  escalate_at_ = std::min(escalate_at_, after_seconds(Clock::now(), opts_.stop_timeout_s));
}

// Wait for a signal, a child's exit, the escalation, an observer's deadline or the tick.
void Supervisor::wait_for_event() {
  std::vector<pollfd> fds{{signals_->fd(), POLLIN, 0}};
  for (auto& e : children_)
    if (e.child.running && e.proc->pidfd() >= 0) fds.push_back({e.proc->pidfd(), POLLIN, 0});
  auto until = std::min(Clock::now() + opts_.tick, escalate_at_);
  for (const Observer* o : observers_) until = std::min(until, o->next_deadline());
  const auto wait_ms = std::max<long long>(
      0, std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()).count());
  if (::poll(fds.data(), fds.size(), static_cast<int>(wait_ms)) < 0 && errno != EINTR)
    throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
}

// The first signal stops everything (SIGKILL after the stop timeout), a second kills at once.
void Supervisor::take_signals() {
  for (int sig = signals_->take(); sig != 0; sig = signals_->take()) {
    ++signals_seen_;
    log_warn("signal", {{"signal", sig}, {"action", signals_seen_ == 1 ? "forwarding SIGTERM" : "SIGKILL"}});
    if (signals_seen_ == 1) {
      begin_stop("signal");
    } else {
      signal_all(SIGKILL);
    }
  }
}

void Supervisor::escalate_when_due(Clock::time_point now) {
  if (now < escalate_at_ || running_count() == 0) return;
  std::vector<std::string> names;
  for (const auto& e : children_)
    if (e.child.running) names.push_back(e.child.spec.name);
  log_warn("escalating", {{"to", "SIGKILL"}, {"still_running", names}, {"after_s", opts_.stop_timeout_s}});
  signal_all(SIGKILL);
  escalate_at_ = Clock::time_point::max() - std::chrono::hours(1);  // once (and no second stop)
}

void Supervisor::reap(Clock::time_point now) {
  for (ChildId id = 0; id < children_.size(); ++id) {
    Entry& e = children_[id];
    if (!e.child.running) continue;
    const auto code = e.proc->poll();
    if (!code) continue;
    e.child.running = false;
    e.child.code = *code;
    handle_exit(id, now);
  }
}

// Done, stopped, held by an observer, restarted, or failed for good.
void Supervisor::handle_exit(ChildId id, Clock::time_point now) {
  Child& c = children_[id].child;
  for (Observer* o : observers_) o->on_exited(id, c, now);
  const bool stopping = signals_seen_ > 0 || failed_ || sidecars_stopped_ || stop_requested_;
  if (c.code == 0) {
    log_info("process_done", {{"process", c.spec.name}});
    return;
  }
  if (stopping) {
    log_info("process_stopped", {{"process", c.spec.name}, {"exit_code", c.code}});
    return;
  }
  const bool restartable = opts_.restart.restarts(c.code, c.restarts);
  for (Observer* o : observers_)
    if (o->on_failed(id, c, restartable, now) == FailureAction::kHold) return;
  if (restartable) {
    ++c.restarts;
    log_warn("process_restarted", {{"process", c.spec.name},
                                   {"exit_code", c.code},
                                   {"restart", c.restarts},
                                   {"max_restarts", opts_.restart.max_restarts},
                                   {"log", c.spec.spawn.stdout_path}});
    for (Observer* o : observers_) o->on_restarting(id, c, now);
    launch(children_[id], true);
    return;
  }
  log_error("process_failed", {{"process", c.spec.name},
                               {"exit_code", c.code},
                               {"restarts", c.restarts},
                               {"log", c.spec.spawn.stdout_path},
                               {"last_line", last_log_line(c.spec.spawn.stdout_path)}});
  // Fail fast: the rest would only wait for the missing one until their timeouts.
  failed_ = true;
  begin_stop("process_failed");
}

void Supervisor::signal_all(int sig) {
  for (auto& e : children_)
    if (e.child.running) e.proc->signal(sig);
}

void Supervisor::begin_stop(const std::string& reason) {
  if (escalate_at_ != Clock::time_point::max()) return;
  signal_all(SIGTERM);
  escalate_at_ = after_seconds(Clock::now(), opts_.stop_timeout_s);
  log_info("stopping", {{"reason", reason}, {"running", running_count()}, {"sigkill_after_s", opts_.stop_timeout_s}});
}

void Supervisor::stop(const std::string& reason) {
  stop_requested_ = true;
  begin_stop(reason);
}

void Supervisor::fail(const std::string& reason) {
  failed_ = true;
  if (running_count() > 0) begin_stop(reason);
}

void Supervisor::signal(ChildId id, int sig) {
  Entry& e = children_.at(id);
  if (e.child.running) e.proc->signal(sig);
}

const Supervisor::Child& Supervisor::child(ChildId id) const { return children_.at(id).child; }
std::size_t Supervisor::size() const { return children_.size(); }
int Supervisor::running_count() const {
  int n = 0;
  for (const auto& e : children_) n += e.child.running ? 1 : 0;
  return n;
}
int Supervisor::signals_seen() const { return signals_seen_; }
bool Supervisor::failed() const { return failed_; }
bool Supervisor::stopping() const { return escalate_at_ != Clock::time_point::max(); }
bool Supervisor::sidecars_stopped() const { return sidecars_stopped_; }

}  // namespace fdpe::runtime
