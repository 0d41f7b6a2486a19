#pragma once
// SIGINT/SIGTERM → a callback on a dedicated thread (never inside a signal handler).
#include <functional>
#include <memory>

namespace fdpe::runtime {

/// Blocks SIGINT and SIGTERM in the calling thread (and every thread it creates afterwards)
/// and starts a thread that waits for them and calls on_signal(signo) for each. Call it first
/// in main, before any library starts threads. The returned guard stops the thread on destruction.
class StopSignals {
 public:
  explicit StopSignals(std::function<void(int)> on_signal);
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::runtime
