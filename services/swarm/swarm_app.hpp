#pragma once
// fdpe-swarm up: a local launcher. Starts fdpe-datagen and K fdpe-agent processes on this host,
// restarts the ones that fail (--restart on-failure, like systemd's Restart= and compose's
// restart:), can kill agents on purpose (--chaos-kills), shows live progress from the agents'
// DDS status topic, forwards SIGINT/SIGTERM (escalating to SIGKILL), gathers the agents'
// results into the same results folder as fdpe-sim (Figure 1, curves, summary), and checks them
// bit for bit against the in-process simulator.
#include <cstdint>
#include <string>
#include <vector>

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
  /// Restart a process that exits with a failure (any code but 0, 2 bad config, 4 diverged, 5
  /// stopped, 7 integrity), at most max_restarts times per process.
  bool restart_on_failure = false;
  int max_restarts = 5;
  /// Kill this many agents with SIGKILL at random moments (needs restart_on_failure), chosen by
  /// chaos_seed among chaos_agents (empty: any agent). One kill at a time: the next one waits
  /// until the previous victim has recovered (computes past the round where it died).
  int chaos_kills = 0;
  std::uint64_t chaos_seed = 1;
  std::vector<int> chaos_agents;
  /// After SIGTERM, children get this long to exit before SIGKILL.
  double stop_timeout_s = 10.0;
  /// Continue the agents' checkpoints of an interrupted session instead of discarding them.
  bool resume = false;
  /// > 0: run the swarm over this many network namespaces ("hosts", fdpe/netlab/netlab.hpp)
  /// joined by a bridge: agent k on host k % hosts, fdpe-datagen and the launcher's own status
  /// monitor on the station. The namespaces are removed when the launcher ends.
  int hosts = 0;
  double loss_percent = 0.0;   ///< with hosts: UDP loss on every host's input, percent
  bool drop_multicast = false; ///< with hosts: no multicast between hosts (Discovery Server needed)
  std::string discovery_server_bin;  ///< default: fast-discovery-server on PATH (fastdds-tools)
};

class SwarmApp {
 public:
  /// Throws config::ConfigError for inconsistent options (e.g. chaos without restarts).
  SwarmApp(config::Config cfg, SwarmOptions opts);
  /// Blocks SIGINT/SIGTERM itself; call before any thread exists. Returns 0 when every
  /// process finished with 0 (and, when compared, the results match the simulator bit for bit),
  /// 6 when a process failed for good, 5 when stopped by a signal, 1 when the results differ
  /// from the simulator.
  int run();

 private:
  config::Config cfg_;
  SwarmOptions opts_;
};

}  // namespace fdpe::services
