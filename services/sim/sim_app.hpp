#pragma once
// fdpe-sim's application object: runs every configured algorithm over the in-process network,
// shows progress, and writes the results folder. main() only builds it and maps signals to stop().
#include <atomic>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/stop.hpp"

namespace fdpe::services {

struct SimOptions {
  std::string out_dir;                   ///< overrides output.dir when non-empty
  std::optional<std::int64_t> epochs;    ///< overrides algorithm.epochs
  std::vector<std::string> only;         ///< run only these run names (empty = all)
  std::optional<bool> progress;          ///< overrides output.progress
  bool alone = false;                    ///< also run each agent alone (sets output.alone)
};

class SimApp {
 public:
  SimApp(config::Config cfg, SimOptions opts);
  /// Runs everything; returns an ExitCode (0 ok, 4 diverged, 5 stopped). Throws on I/O errors
  /// and on invalid scenarios (core::Error), which main maps to exit codes.
  int run();
  /// Thread-safe: ends the current run at the next epoch boundary.
  void stop() { stop_.request_stop(); }

 private:
  config::Config cfg_;
  SimOptions opts_;
  core::StopSource stop_;
};

}  // namespace fdpe::services
