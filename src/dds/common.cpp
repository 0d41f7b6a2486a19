#include <algorithm>
#include <cmath>

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"

namespace fdpe::dds::detail {

Clock::time_point deadline_after(double seconds) {
  if (!(seconds < 1e8)) return Clock::time_point::max();
  if (seconds < 0) seconds = 0;
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

void Keepalive::set(double period_s, std::function<void()> fn) {
  std::lock_guard<std::mutex> lk(mu_);
  fn_ = std::move(fn);
  if (!fn_ || !(period_s > 0)) {
    fn_ = nullptr;
    next_.store(Clock::time_point::max().time_since_epoch().count());
    return;
  }
  period_ = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(period_s));
  next_.store((Clock::now() + period_).time_since_epoch().count());
}

Clock::time_point Keepalive::tick(Clock::time_point now) {
  const Clock::time_point next{Clock::duration{next_.load(std::memory_order_relaxed)}};
  if (now < next) return next;
  std::lock_guard<std::mutex> lk(mu_);
  if (!fn_) return Clock::time_point::max();
  const Clock::time_point again_due{Clock::duration{next_.load(std::memory_order_relaxed)}};
  if (now < again_due) return again_due;  // another thread's wait has just pinged
  fn_();
  const Clock::time_point again = now + period_;
  next_.store(again.time_since_epoch().count(), std::memory_order_relaxed);
  return again;
}

bool wait_logged(Signals& s, Keepalive& keepalive, double timeout_s, double log_interval_s, const core::StopToken& stop,
                 const std::function<bool()>& ready, const std::function<void()>& on_log) {
  const auto deadline = deadline_after(timeout_s);
  const auto interval = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(log_interval_s > 0 ? log_interval_s : 1e7));
  auto next_log = log_interval_s > 0 ? Clock::now() + interval : Clock::time_point::max();
  const core::StopCallback wake(stop, [&s] { notify_under_lock(s.mu, s.cv); });
  std::unique_lock<std::mutex> lk(s.mu);
  for (;;) {
    if (ready()) return true;
    if (s.stopped || stop.stop_requested()) return false;
    const auto now = Clock::now();
    if (now >= deadline) return false;
    if (now >= next_log) {
      lk.unlock();
      on_log();
      lk.lock();
      next_log = now + interval;
      continue;
    }
    lk.unlock();
    const auto ka = keepalive.tick(now);
    lk.lock();
    // Re-checked under the lock: a stop or a state change while it was released has notified
    // nobody who is waiting yet.
    if (ready()) return true;
    if (s.stopped || stop.stop_requested()) return false;
    s.cv.wait_until(lk, std::min({deadline, next_log, ka}));
  }
}

void check_bounded(const std::string& what, const std::string& value, std::size_t bound) {
  core::ensure(value.size() <= bound, what + " must be at most " + std::to_string(bound) + " characters (got " +
                                          std::to_string(value.size()) + ")");
}

void check_bounded(const std::string& what, std::size_t size, std::size_t bound) {
  core::ensure(size <= bound,
               what + " must have at most " + std::to_string(bound) + " entries (got " + std::to_string(size) + ")");
}

bool all_finite(const std::vector<double>& v) {
  return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
}

long long now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace fdpe::dds::detail

namespace fdpe::dds::detail {

std::string refusal_reason(const Participant::Impl& p) {
  if (p.identity.empty()) return "inconsistent QoS";
  return "inconsistent QoS, or not allowed by the DDS-Security permissions of " + p.identity +
         " (Fast DDS logs the rule as a fastdds line)";
}

WriterEndpoint::WriterEndpoint(Participant::Impl& p, Endpoint e, const std::string& partition,
                               const std::function<void(fdds::DataWriterQos&)>& adjust)
    : p_(p) {
  fdds::PublisherQos pq = fdds::PUBLISHER_QOS_DEFAULT;
  if (!partition.empty()) pq.partition().push_back(partition.c_str());
  publisher_ = ensure_created(p.participant->create_publisher(pq),
                              std::string("cannot create DDS publisher for ") + topic_name(e));
  fdds::DataWriterQos wq = p.writer_qos(publisher_, e);
  if (adjust) adjust(wq);
  writer_ = publisher_->create_datawriter(p.topic(e), wq, &listener_, fdds::StatusMask::publication_matched());
  if (writer_ == nullptr) {
    p.participant->delete_publisher(publisher_);
    throw std::runtime_error(std::string("cannot create DataWriter on ") + topic_name(e) + " (profile " +
                             writer_profile(e) + "): " + refusal_reason(p));
  }
}

WriterEndpoint::~WriterEndpoint() {
  writer_->set_listener(nullptr);
  publisher_->delete_datawriter(writer_);
  p_.participant->delete_publisher(publisher_);
}

void WriterEndpoint::write(void* sample, const std::string& what) {
  if (!writer_->write(sample)) throw std::runtime_error(what + " failed");
}

int WriterEndpoint::matched() const {
  std::lock_guard<std::mutex> lk(sig_.mu);
  return sig_.writer_matched;
}

bool WriterEndpoint::wait_matched(int count, double timeout_s, const core::StopToken& stop,
                                  const std::function<void()>& on_log) {
  return wait_logged(sig_, p_.keepalive, timeout_s, p_.cfg.log_interval_s, stop, [&] { return sig_.writer_matched >= count; },
                     on_log);
}

bool WriterEndpoint::wait_acknowledged(double timeout_s, const core::StopToken& stop, const std::string& what) {
  const auto deadline = deadline_after(timeout_s);
  const double interval = p_.cfg.log_interval_s > 0 ? p_.cfg.log_interval_s : 1e7;
  auto next_log = deadline_after(interval);
  for (;;) {
    if (stop.stop_requested()) return false;
    // Fast DDS cannot interrupt wait_for_acknowledgments: wait in 100 ms slices, so that a stop is
    // seen within one slice.
    if (writer_->wait_for_acknowledgments(to_duration(0.1)) == ReturnCode_t::RETCODE_OK) return true;
    const auto now = Clock::now();
    p_.keepalive.tick(now);
    if (now >= deadline) return false;
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", what}, {"readers_matched", matched()}});
      next_log = deadline_after(interval);
    }
  }
}

}  // namespace fdpe::dds::detail
