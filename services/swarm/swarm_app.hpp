#pragma once
// fdpe-swarm up: a local launcher. Starts fdpe-datagen and K fdpe-agent processes on this host,
// shows live progress from the agents' DDS status topic, forwards SIGINT/SIGTERM, gathers the
// agents' results into the same results folder as fdpe-sim (Figure 1, curves, summary), and
// checks them bit for bit against the in-process simulator.
#include <string>

#include "fdpe/config/config.hpp"

namespace fdpe::services {

struct SwarmOptions {
  std::string config_path;    ///< the YAML every process reads
  std::string results_dir;    ///< overrides output.dir
  std::string agent_bin;      ///< default: next to fdpe-swarm, or ../agent/fdpe-agent
  std::string datagen_bin;    ///< default: next to fdpe-swarm, or ../datagen/fdpe-datagen
  bool compare_with_simulator = true;
  bool progress = true;
  int participant_id_base = -1;  ///< >= 0: fixed RTPS ids (datagen base, monitor base+1, agent k base+2+k)
};

class SwarmApp {
 public:
  SwarmApp(config::Config cfg, SwarmOptions opts);
  /// Blocks SIGINT/SIGTERM/SIGCHLD itself; call before any thread exists. Returns 0 when every
  /// process exited 0 (and, when compared, the results match the simulator bit for bit),
  /// 6 when a process failed, 1 when the results differ from the simulator.
  int run();

 private:
  config::Config cfg_;
  SwarmOptions opts_;
};

}  // namespace fdpe::services
