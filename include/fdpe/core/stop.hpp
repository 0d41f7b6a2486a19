#pragma once
// One way to stop: a stop source, the tokens it hands out, and callbacks that run when a stop is
// requested (C++20's std::stop_source / stop_token / stop_callback, for C++17). A blocking wait
// registers a StopCallback that notifies its own condition variable, so a stop wakes it at once:
// no polling in slices, no pointers to the object being waited on.
#include <cstdint>
#include <functional>
#include <memory>

namespace fdpe::core {

namespace detail {
struct StopState;
}

class StopToken;

/// Owns the stop state. Copies share it.
class StopSource {
 public:
  StopSource();
  /// Requests a stop: runs every registered callback once, on the calling thread, then returns.
  /// Later calls do nothing. Thread-safe. Not async-signal-safe (it locks a mutex): call it from
  /// a thread, e.g. one that waits in sigwait().
  void request_stop() const;
  bool stop_requested() const;
  StopToken token() const;

 private:
  std::shared_ptr<detail::StopState> state_;
};

/// A view of a stop source. A default-constructed token can never be stopped.
class StopToken {
 public:
  StopToken() = default;
  bool stop_requested() const;
  bool stop_possible() const { return state_ != nullptr; }

 private:
  friend class StopSource;
  friend class StopCallback;
  explicit StopToken(std::shared_ptr<detail::StopState> s) : state_(std::move(s)) {}
  std::shared_ptr<detail::StopState> state_;
};

/// Runs `fn` when a stop is requested, or at once (in the constructor) if it already was. The
/// destructor unregisters it and, if `fn` is running on another thread, waits for it to return,
/// so that `fn` never runs after its captures are gone. `fn` must not destroy this callback.
class StopCallback {
 public:
  StopCallback(const StopToken& token, std::function<void()> fn);
  ~StopCallback();
  StopCallback(const StopCallback&) = delete;
  StopCallback& operator=(const StopCallback&) = delete;

 private:
  std::shared_ptr<detail::StopState> state_;
  std::uint64_t id_ = 0;
};

}  // namespace fdpe::core
