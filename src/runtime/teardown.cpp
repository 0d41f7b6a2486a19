#include "fdpe/runtime/teardown.hpp"

#include <chrono>
#include <cstdlib>

#include "fdpe/runtime/log.hpp"

namespace fdpe::runtime {

void TeardownDeadline::arm(double seconds, int exit_code, const std::string& what) {
  if (watcher_.joinable()) return;
  watcher_ = std::thread([this, seconds, exit_code, what] {
    std::unique_lock<std::mutex> lk(mu_);
    if (cv_.wait_for(lk, std::chrono::duration<double>(seconds), [this] { return done_; })) return;
    log_error("teardown_stuck", {{"waited_s", seconds},
                                 {"in", what},
                                 {"exit_code", exit_code},
                                 {"action", "exiting without the rest of the teardown; results and checkpoints are "
                                            "already written"}});
    std::_Exit(exit_code);
  });
}

TeardownDeadline::~TeardownDeadline() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    done_ = true;
  }
  cv_.notify_all();
  if (watcher_.joinable()) watcher_.join();
}

}  // namespace fdpe::runtime
