#pragma once
// The part of the configuration that the DDS transport (fdpe_dds) reads: the `dds` section and
// the sizes that the wire types bound. src/dds includes this, not config.hpp, which carries the
// whole configuration and the core's headers with it.
#include <cstddef>
#include <string>
#include <vector>

namespace fdpe::config {

struct DdsConfig {
  int domain = 0;                          ///< DDS domain id, 0..232
  std::string profiles_file;               ///< XML profiles; empty = $FASTRTPS_DEFAULT_PROFILES_FILE or built-in
  std::string participant_profile = "fdpe_participant";
  double start_timeout_s = 120.0;          ///< start barrier: neighbours matched + data received
  double iteration_timeout_s = 30.0;       ///< a live neighbour we wait for, silent (no vector, no keepalive) this long
  double end_timeout_s = 30.0;             ///< end barrier: a finished neighbour confirms our finish
  double rejoin_timeout_s = 60.0;          ///< a lost neighbour (liveliness lapsed, or exited unfinished) may come back this long
  double hello_interval_s = 0.5;           ///< handshake re-announcements; keepalives while waiting
  double resend_after_s = 1.0;             ///< a missing neighbour vector is re-requested after this long (doubling)
  double log_interval_s = 2.0;             ///< how often a waiting agent logs what it waits for
  double liveliness_lease_s = 5.0;         ///< a neighbour silent this long is reported lost
  int heartbeat_ms = 20;                   ///< reliable writer heartbeat period
  /// How combine vectors travel (docs/dds.md): kReliable = RELIABLE DDS on fdpe_combine, which
  /// repairs every loss; kLockstep = BEST_EFFORT on fdpe_vectors, repaired by the protocol's
  /// adaptive re-sends (hellos, re-requests and liveliness stay on the reliable fdpe_combine).
  /// Every agent of a swarm must use the same (a neighbour's hello says which it uses).
  enum class CombineProtocol { kReliable, kLockstep };
  CombineProtocol combine_protocol = CombineProtocol::kReliable;
  double datagen_linger_s = 120.0;         ///< datagen waits this long for every agent's confirmation
  /// The built-in transport's interfaces (with dds.profiles the XML profile decides): loopback
  /// keeps a swarm on one host; all is for swarms across hosts, containers or namespaces.
  enum class Interfaces { kLoopback, kAll };
  Interfaces interfaces = Interfaces::kLoopback;
  /// Fast DDS Discovery Server: empty = simple (multicast) discovery. Entry i is the server
  /// with id i (`fast-discovery-server -i i`), "IPv4:port" or "IPv4" (port 11811), as in
  /// $ROS_DISCOVERY_SERVER; several entries are redundant servers. Every participant is then a
  /// client of all of them.
  std::vector<std::string> discovery_servers;
  /// Participant announcements (SPDP) every this long after the initial burst; a peer missed
  /// at first (a restart, a lost announcement) is found within about one period.
  double announce_period_s = 2.0;
  /// DDS-Security (docs/security.md), a decision in three states. kOn: security_dir is a folder
  /// written by `fdpe-swarm certs` (the CA certificates, the signed governance and one folder
  /// per identity); relative paths are relative to the YAML's folder. kOff (YAML `off`): plain
  /// DDS, asked for, and every participant warns. kUnset (omitted): plain DDS on one host only;
  /// a participant whose traffic can leave the host refuses to start (dds::Participant).
  enum class Security { kUnset, kOff, kOn };
  Security security = Security::kUnset;
  std::string security_dir;  ///< kOn only; empty otherwise
  /// Unicast discovery (docs/security.md): the IPv4 addresses of the hosts where this swarm's
  /// participants run. When set, participants announce themselves to every participant id of
  /// every listed address and use no multicast; required where multicast is unwanted or, under
  /// DDS-Security, unreliable (Fast DDS 2.9.1, eProsima/Fast-DDS#3373). Empty = multicast.
  std::vector<std::string> peers;
  /// Derived, not read from YAML: the most participants of this swarm on one host (agents,
  /// datagen, the launcher's monitor, and kSpareParticipants for monitors and tools). The
  /// loader sets it to swarm.agents + kSpareParticipants; 0 = unknown (fdpe_dds assumes 32).
  int local_participants = 0;
};
inline constexpr int kSpareParticipants = 8;

/// Sizes a config may have, checked when it loads (file:line), because the DDS wire types bound
/// them (idl/fdpe.idl; src/dds checks these against its own bounds at compile time).
inline constexpr int kMaxAgents = 1024;              ///< instances of the keyed status/trajectory topics
inline constexpr int kMaxSamples = 100000;           ///< a trajectory holds <= 200000 states, 2 per transition (not for dataset: the file is local)
inline constexpr std::size_t kMaxRunIdLength = 64;   ///< string<64> run_id
inline constexpr int kMaxFeatures = 512;            ///< M: a combine vector holds 2M <= 1024 values (core::kMaxMdpFeatures)
inline constexpr int kMaxMdpStates = 4096;          ///< finite_mdp states: one behaviour value each (core::kMaxMdpStates)

}  // namespace fdpe::config
