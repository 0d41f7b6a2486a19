#pragma once
// A bound on a service's teardown. Once an agent has written its results and logged agent_end,
// deleting its DDS entities should take well under a second. Fast DDS 2.9.1 can instead spin
// forever in StatefulWriter::add_gaps_for_holes_in_history_ on its event thread while holding the
// writer's mutex, so that delete_datawriter() never returns (seen once, at shutdown, with 40%
// packet loss: docs/networks.md). The process would then never exit and its service manager or
// launcher would wait for it. TeardownDeadline ends such a process with the exit code it had
// already decided on, after logging `teardown_stuck`.
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>

namespace fdpe::runtime {

/// Declare it before the objects whose destruction it bounds (it is destroyed after them), and
/// arm() it once the outcome is final. The destructor disarms it and returns at once.
/// Thread safety: arm() and the destructor from one thread.
class TeardownDeadline {
 public:
  TeardownDeadline() = default;
  ~TeardownDeadline();
  TeardownDeadline(const TeardownDeadline&) = delete;
  TeardownDeadline& operator=(const TeardownDeadline&) = delete;

  /// If this object still exists `seconds` from now, logs `teardown_stuck` (with `what`) and
  /// ends the process with std::_Exit(exit_code): no destructors, no atexit handlers. Once only.
  void arm(double seconds, int exit_code, const std::string& what);

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool done_ = false;
  std::thread watcher_;
};

}  // namespace fdpe::runtime
