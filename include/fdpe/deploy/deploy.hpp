#pragma once
// Deployment files generated from a swarm's YAML (docs/deployment.md): the systemd target and
// drop-ins of a one-host lab swarm, and a docker-compose file. Pure text from config::Config;
// fdpe-swarm writes them (`fdpe-swarm systemd`, `fdpe-swarm compose`).
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"

namespace fdpe::deploy {

/// The service manager's timeouts for an agent unit, in whole seconds.
struct UnitTimeouts {
  long start_s = 0;     ///< TimeoutStartSec: READY=1 comes after the data and the start barrier
  long watchdog_s = 0;  ///< WatchdogSec: the agent pings at half of it, also while it waits
  long stop_s = 0;      ///< TimeoutStopSec: SIGTERM to exit
  long abort_s = 0;     ///< TimeoutAbortSec: the watchdog's SIGABRT to SIGKILL (a SIGSTOPped
                        ///< process never handles SIGABRT: this bounds how long it stays hung)
  long start_limit_interval_s = 0;  ///< StartLimitIntervalSec (with StartLimitBurst=5, RestartSec=2)
};

/// The units' StartLimitBurst and RestartSec (fixed in services/systemd/fdpe-agent@.service.in).
inline constexpr long kStartLimitBurst = 5;
inline constexpr long kRestartSec = 2;

/// The relation between the units' timeouts and the DDS timeouts, one line each:
///   TimeoutStartSec >= 2 * dds.start_timeout_s + 30 (the data wait, then the start barrier, each
///                      up to dds.start_timeout_s, and the process's own start)
///   2 <= WatchdogSec <= min(dds.iteration_timeout_s, dds.rejoin_timeout_s) / 3, and
///   TimeoutAbortSec <= WatchdogSec (a hung agent is killed within 2 x WatchdogSec, restarted
///                      after RestartSec=2 and back before its neighbours give up on it)
///   TimeoutStopSec  >= dds.end_timeout_s + 15 (an agent stopping in the end barrier)
///   StartLimitIntervalSec < StartLimitBurst x (dds.start_timeout_s + RestartSec): five starts
///                      that each timed out waiting for a neighbour never trip the start limit
///                      (the agent keeps retrying until the neighbour is back), fast crash loops do
/// Empty when `t` fits `d`; otherwise one message per relation that fails, naming both values.
std::vector<std::string> check_unit_timeouts(const UnitTimeouts& t, const config::DdsConfig& d);
/// The smallest start and stop timeouts and the largest watchdog (at most 10 s) that fit `d`;
/// TimeoutAbortSec = WatchdogSec; StartLimitIntervalSec the largest below the bound, at most 600.
/// Throws config::ConfigError when no watchdog fits (the DDS timeouts are below 6 s).
UnitTimeouts unit_timeouts_for(const config::DdsConfig& d, const std::string& source);

/// `fdpe-swarm systemd`: file name (relative to the unit folder) -> content:
///   fdpe-swarm.target                        wants fdpe-datagen and fdpe-agent@0..K-1
///   fdpe-agent@.service.d/50-fdpe-swarm.conf   FDPE_CONFIG=config_path and unit_timeouts_for()
///                                              (StartLimitIntervalSec in its [Unit] section)
///   fdpe-datagen.service.d/50-fdpe-swarm.conf  FDPE_CONFIG=config_path
/// `config_path` is where the units read the YAML (absolute). Throws config::ConfigError.
std::map<std::string, std::string> systemd_units(const config::Config& cfg, const std::string& config_path);

struct ComposeOptions {
  std::string config_mount;   ///< the YAML on the Docker host, relative to the compose file's folder
  std::string image = "fdpe:latest";
  std::string build_context;  ///< when set: a build section (context relative to the compose file)
  std::string dockerfile = "docker/Dockerfile";  ///< relative to build_context
  std::string command_line;   ///< how it was generated, for the header
  int max_restarts = 5;       ///< restart: on-failure:N
  /// Under dds.security, relative to the compose file: the security folder (each container
  /// gets the public files and its own identity's, file by file) and the key copies of
  /// write_container_keys() (each container gets its own as the secret fdpe-key).
  std::string security_mount, secrets_mount;
  std::string subnet = "10.211.0.0/24";  ///< under security: datagen .2, agent k .(10+k)
};
/// The image's user (docker/Dockerfile: fdpe, uid 10001).
inline constexpr unsigned kContainerUid = 10001;
/// Copies each identity's key (datagen, agent-<k>) of cfg's security folder to
/// <dir>/<identity>.key.pem, owned by `uid`, mode 0400: compose binds file secrets with the
/// host's owner and mode, so the container's user alone can read its own. Throws
/// config::ConfigError naming the file (not root: cannot chown).
void write_container_keys(const config::Config& cfg, const std::filesystem::path& dir, unsigned uid);

/// `fdpe-swarm compose`: one service per agent and one for the data generator on a bridge
/// network, each with a state and results volume of its own, restart on-failure:N, a healthcheck on each
/// process's health file (fresh while its thread makes progress), stop on SIGTERM with a grace
/// period above the end barrier's wait. Throws config::ConfigError when the DDS profile cannot
/// reach other containers (loopback or shared memory). Under dds.security each container gets
/// only the CA certificates, the governance, the CRL when present and its own identity, its key
/// as a secret, a fixed address, and `--peers` with every address.
std::string compose_file(const config::Config& cfg, const ComposeOptions& o);

/// In a container: where the YAML is mounted, the state volume, the health file.
inline constexpr const char* kContainerConfig = "/etc/fdpe/swarm.yaml";
inline constexpr const char* kContainerState = "/var/lib/fdpe";
inline constexpr const char* kContainerHealthFile = "/tmp/fdpe-health";

}  // namespace fdpe::deploy
