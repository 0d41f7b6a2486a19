#pragma once
// One Fast DDS DomainParticipant per process. Every other fdpe_dds class (exchange, trajectory,
// status and reference I/O) creates its publisher/subscriber inside a Participant. This header
// does not expose Fast DDS: services build against it without the Fast DDS headers.
#include <functional>
#include <memory>
#include <string>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/errors.hpp"

namespace fdpe::dds {

/// A participant whose traffic can leave the host with dds.security unset, or DDS-Security over
/// multicast discovery: a configuration error (services exit 2), before the domain is joined.
class SecurityDecisionError : public core::Error {
 public:
  using core::Error::Error;
};

/// Throws SecurityDecisionError, before any participant exists, when dds.security is unset and
/// the traffic of a participant of `cfg` could leave the host, or when `away_anyway` (a reason
/// the caller knows, e.g. "--hosts 10") is not empty. For launchers and generators: the same
/// rule as the participant's.
void check_security_decision(const config::DdsConfig& cfg, const std::string& away_anyway = {});

/// RAII DomainParticipant.
///
/// QoS source, in order of precedence (docs/dds.md):
///  1. cfg.profiles_file, when set: loaded with load_XML_profiles_file(); the participant uses
///     the profile cfg.participant_profile, which must exist there.
///  2. else $FASTRTPS_DEFAULT_PROFILES_FILE, when set: loaded with load_profiles(); the profile
///     cfg.participant_profile is used when the file defines it, else the file's default.
///  3. else the built-in QoS, equivalent to config/dds/fdpe-profiles.xml.
/// With XML loaded, each endpoint uses its XML profile (fdpe_combine_writer, ...) when the file
/// defines it and the built-in QoS otherwise. DdsConfig::heartbeat_ms and liveliness_lease_s
/// then override the profile's values (a value <= 0 keeps the profile's).
///
/// Thread safety: construction and destruction on one thread; the endpoints created inside may
/// be used from their own threads.
class Participant {
 public:
  /// Creates the participant on cfg.domain, named `name` (e.g. "fdpe-agent-3").
  /// `participant_id` < 0 lets Fast DDS choose a free RTPS participant id (ports); >= 0 fixes it,
  /// which is how more than ~120 participants per host and domain are run (docs/dds.md).
  /// With cfg.security_dir set, the participant authenticates as `identity` (security::
  /// identities(): "agent-3", "datagen", "monitor") with the PKI-DH, Access-Permissions and
  /// AES-GCM-GMAC plugins; its files are checked first (security::check_participant()).
  /// Discovery: unicast to every participant id of cfg.peers when set; under security with no
  /// peers, unicast over loopback on one host. Throws SecurityDecisionError when dds.security
  /// is unset and the traffic can leave the host (a transport not limited to 127.0.0.1, or a
  /// remote server or peer), or when security would use multicast discovery; logs
  /// dds_security_off when it is off.
  /// Throws std::runtime_error with a one-line message (unreadable profiles file, unknown
  /// profile, a security file missing, expired or signed by another CA, no identity given,
  /// participant creation failure such as ports exhausted).
  Participant(const config::DdsConfig& cfg, const std::string& name, int participant_id = -1,
              const std::string& identity = {});
  /// delete_contained_entities(), then delete_participant(). Endpoint objects created on this
  /// participant must be destroyed first.
  ~Participant();
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  const std::string& name() const;
  int domain() const;
  /// Where the participant's QoS came from: the XML path, "$FASTRTPS_DEFAULT_PROFILES_FILE=<path>",
  /// or "built-in".
  const std::string& qos_source() const;
  const config::DdsConfig& config() const;
  /// Whether DDS-Security is on (cfg.security_dir set).
  bool secure() const;

  /// Every wait of an endpoint built on this participant (data, acknowledgements, statuses, the
  /// exchange's barriers and rounds) wakes at least every `period_s` to call `ping` on the
  /// waiting thread, and the exchange calls it on its rounds when due: the thread that runs the
  /// agent proves it is alive (sd_notify WATCHDOG=1), also while it waits legitimately, and a
  /// hung thread stops the pings. `ping` must be quick and must not call into this participant.
  /// A period <= 0 or an empty function switches it off. Thread-safe.
  void set_keepalive(double period_s, std::function<void()> ping);

  /// Internal: the Fast DDS side, for fdpe_dds's own sources (defined in src/dds/detail.hpp).
  struct Impl;
  Impl& impl() { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
