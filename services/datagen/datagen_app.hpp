#pragma once
// fdpe-datagen's application object: generates every agent's trajectories from the seed with
// the same core code as the simulator, publishes them (RELIABLE, TRANSIENT_LOCAL, keyed by agent)
// with the references, writes the dataset export, and stays up until every agent confirmed.
#include <string>

#include "fdpe/config/config.hpp"
#include "fdpe/core/stop.hpp"

namespace fdpe::services {

struct DatagenOptions {
  int participant_id = -1;
  std::string results_dir;  ///< overrides output.dir (the export goes to <dir>/dataset)
  bool linger_forever = false;  ///< keep serving late joiners until stopped (daemon mode)
};

class DatagenApp {
 public:
  DatagenApp(config::Config cfg, DatagenOptions opts);
  /// Returns 0 when every agent confirmed its data, 3 when datagen_linger_s passed first
  /// (the log names the missing agents), 5 when stopped by a signal. With --serve it keeps
  /// serving after the confirmations and returns 0 when stopped.
  int run();
  /// Thread-safe: wakes every wait.
  void stop() { stop_.request_stop(); }

 private:
  config::Config cfg_;
  DatagenOptions opts_;
  core::StopSource stop_;
};

}  // namespace fdpe::services
