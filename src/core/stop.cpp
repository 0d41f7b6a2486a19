#include "fdpe/core/stop.hpp"

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <thread>

namespace fdpe::core {

namespace detail {
struct StopState {
  std::atomic<bool> stopped{false};
  std::mutex mu;
  std::condition_variable cv;                 // signalled when a running callback returns
  std::map<std::uint64_t, std::function<void()>> callbacks;
  std::uint64_t next_id = 1;
  std::uint64_t running = 0;                  // id of the callback being run, 0 if none
  std::thread::id runner;                     // the thread running callbacks
};
}  // namespace detail

StopSource::StopSource() : state_(std::make_shared<detail::StopState>()) {}

void StopSource::request_stop() const {
  auto& s = *state_;
  std::unique_lock<std::mutex> lk(s.mu);
  if (s.stopped.exchange(true)) return;
  s.runner = std::this_thread::get_id();
  while (!s.callbacks.empty()) {
    auto it = s.callbacks.begin();
    const std::uint64_t id = it->first;
    std::function<void()> fn = std::move(it->second);
    s.callbacks.erase(it);
    s.running = id;
    lk.unlock();
    fn();
    lk.lock();
    s.running = 0;
    s.cv.notify_all();
  }
}

bool StopSource::stop_requested() const { return state_->stopped.load(); }

StopToken StopSource::token() const { return StopToken(state_); }

bool StopToken::stop_requested() const { return state_ && state_->stopped.load(); }

StopCallback::StopCallback(const StopToken& token, std::function<void()> fn) : state_(token.state_) {
  if (!state_) return;
  {
    std::lock_guard<std::mutex> lk(state_->mu);
    if (!state_->stopped.load()) {
      id_ = state_->next_id++;
      state_->callbacks.emplace(id_, std::move(fn));
      return;
    }
  }
  fn();  // already stopped: run it now, outside the lock
}

StopCallback::~StopCallback() {
  if (!state_ || id_ == 0) return;
  std::unique_lock<std::mutex> lk(state_->mu);
  if (state_->callbacks.erase(id_) > 0) return;
  // Taken by request_stop(): wait until it has returned, unless this thread is the one running it.
  if (state_->runner == std::this_thread::get_id()) return;
  state_->cv.wait(lk, [&] { return state_->running != id_; });
}

}  // namespace fdpe::core
