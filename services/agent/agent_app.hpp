#pragma once
// fdpe-agent's application object: one agent of the swarm. It discovers its neighbours over
// DDS, receives its trajectories from fdpe-datagen, builds features with the core, and drives
// the same per-agent algorithm objects as the simulator through the DDS exchange.
#include <atomic>
#include <mutex>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"

namespace fdpe::services {

struct AgentOptions {
  int id = -1;                    ///< agent id in [0, swarm.agents)
  int participant_id = -1;        ///< RTPS participant id (-1: Fast DDS picks one)
  std::vector<std::string> only;  ///< run only these runs (by name); empty = all
  std::string results_dir;        ///< overrides output.dir
};

class AgentApp {
 public:
  /// Validates the id against the config; throws config::ConfigError with a one-line message.
  AgentApp(config::Config cfg, AgentOptions opts);
  /// Runs the agent to completion. Returns an ExitCode: 0 done, 3 timeout/peer lost,
  /// 4 diverged, 5 stopped by signal. Throws std::runtime_error for DDS set-up failures.
  int run();
  /// Thread-safe: wakes every wait; run() returns kExitStopped soon after.
  void stop();

 private:
  config::Config cfg_;
  AgentOptions opts_;
  std::atomic<bool> stop_{false};
  std::mutex exchange_mu_;                ///< held by stop() while it uses exchange_, and when run() drops it
  void* exchange_ = nullptr;              ///< the live DdsNeighbourExchange, for stop()
};

}  // namespace fdpe::services
