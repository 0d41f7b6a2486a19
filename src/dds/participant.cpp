#include "fdpe/dds/participant.hpp"

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/builtin/data/WriterProxyData.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <algorithm>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>

#include "detail.hpp"
#include "fdpePubSubTypes.h"
#include "wire.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/security/security.hpp"

namespace fdpe::dds {

namespace fdds = eprosima::fastdds::dds;
using detail::Endpoint;
using detail::ReturnCode_t;

namespace detail {

RepeatFilter::Verdict RepeatFilter::admit(const std::string& message, Clock::time_point now) {
  std::lock_guard<std::mutex> lk(mu_);
  if (seen_.size() >= kMaxDistinct && seen_.find(message) == seen_.end()) seen_.clear();
  Seen& s = seen_[message];
  if (s.total == 0 || now - s.window_start >= kWindow) {
    s.window_start = now;
    s.in_window = 0;
  }
  ++s.total;
  ++s.in_window;
  Verdict v;
  v.write = s.in_window <= kFirst || s.total % kEvery == 0;
  v.total = s.total;
  v.in_window = s.in_window;
  v.skipped = s.skipped;
  s.skipped = v.write ? 0 : s.skipped + 1;
  return v;
}

}  // namespace detail

namespace {

// Forwards Fast DDS's own log entries (warnings and errors) into FDPE's JSON log lines, so that
// stdout/stderr stay machine-readable; a message that repeats is kept to what
// detail::RepeatFilter admits, with its count.
class JsonLogBridge : public fdds::LogConsumer {
 public:
  void Consume(const fdds::Log::Entry& e) override {
    const std::string category = e.context.category ? e.context.category : "";
    const auto v = repeats_.admit(category + '\x1f' + e.message, detail::Clock::now());
    if (!v.write) return;
    nlohmann::json f = {{"category", category}, {"message", e.message}};
    if (v.total > 1) f["repeated"] = v.total;
    if (v.skipped > 0) f["not_logged_since_last"] = v.skipped;
    if (v.in_window == detail::RepeatFilter::kFirst)
      f["note"] = "further repeats within a minute are logged every " + std::to_string(detail::RepeatFilter::kEvery) +
                  "th time";
    if (e.kind == fdds::Log::Kind::Warning && expected(e.message)) {
      runtime::log_debug("fastdds", f);
      return;
    }
    switch (e.kind) {
      case fdds::Log::Kind::Error: runtime::log_error("fastdds", f); break;
      case fdds::Log::Kind::Warning: runtime::log_warn("fastdds", f); break;
      default: runtime::log_debug("fastdds", f); break;
    }
  }

 private:
  detail::RepeatFilter repeats_;

  // Warnings that FDPE's design produces on every run, logged at debug so that real warnings
  // stand out: partitions keep non-neighbours apart by design (Fast DDS reports each such pair
  // as "INCOMPATIBLE QOS ... Different Partitions", O(K^2) lines per swarm); deleting matched
  // endpoints at shutdown; and the one SHM buffer recycled when two participants connect
  // (Fast DDS issue #6206, seen with any segment size; the message is repaired by reliability);
  // and, under DDS-Security, a secure submessage that arrives before its endpoint's key material
  // (thousands per start while the keys are exchanged; dropped and repaired by reliability).
  static bool expected(const std::string& m) {
    return m.find("Different Partitions") != std::string::npos ||
           m.find("Automatically unmatching on ~WriterProxy") != std::string::npos ||
           m.find("Buffer is being invalidated, segment_size may be insufficient") != std::string::npos ||
           m.find("No key material yet") != std::string::npos;
  }
};

void install_log_bridge() {
  static std::once_flag once;
  std::call_once(once, [] {
    // Construct FDPE's log state first, then register the atexit handler: handlers run before
    // the destructors of statics constructed earlier, so Fast DDS (whose log thread outlives
    // main) never calls the bridge once FDPE's logger is gone.
    runtime::log_debug("fastdds_log_bridge");
    fdds::Log::ClearConsumers();
    fdds::Log::RegisterConsumer(std::make_unique<JsonLogBridge>());
    fdds::Log::SetVerbosity(fdds::Log::Kind::Warning);
    std::atexit([] { fdds::Log::ClearConsumers(); });
  });
}

// Fast DDS keeps loaded profiles for the whole process and may refuse a second load of the same
// names, so each file is loaded once per process.
bool load_profiles_file_once(const std::string& path) {
  static std::mutex mu;
  static std::set<std::string> loaded;
  std::lock_guard<std::mutex> lk(mu);
  if (loaded.count(path)) return true;
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(path) != ReturnCode_t::RETCODE_OK)
    return false;
  loaded.insert(path);
  return true;
}

}  // namespace

namespace detail {

void DiscoveryListener::on_publisher_discovery(fdds::DomainParticipant*,
                                               eprosima::fastrtps::rtps::WriterDiscoveryInfo&& info) {
  using Status = eprosima::fastrtps::rtps::WriterDiscoveryInfo::DISCOVERY_STATUS;
  if (info.status == Status::REMOVED_WRITER) return;  // kept: late events still need the owner
  RemoteWriter w{info.info.topicName().to_string(), info.info.m_qos.m_partition.names()};
  const fdds::InstanceHandle_t handle(info.info.guid());
  std::lock_guard<std::mutex> lk(mu_);
  auto it = writers_.find(handle);
  if (it == writers_.end()) {
    writers_.emplace(handle, std::move(w));
    return;
  }
  if (it->second.partitions != w.partitions) it->second.moved = true;  // keeps the first partitions
}

void DiscoveryListener::onParticipantAuthentication(fdds::DomainParticipant*,
                                                    eprosima::fastrtps::rtps::ParticipantAuthenticationInfo&& info) {
  using Status = eprosima::fastrtps::rtps::ParticipantAuthenticationInfo::AUTHENTICATION_STATUS;
  std::ostringstream guid;
  guid << info.guid.guidPrefix;
  if (info.status == Status::AUTHORIZED_PARTICIPANT) {
    runtime::log_info("participant_authenticated", {{"participant", guid.str()}});
    return;
  }
  // A refused peer is tried again at each of its announcements: the first refusal of each
  // remote, then one in 100.
  int n = 0;
  {
    std::lock_guard<std::mutex> lk(mu_);
    n = ++refused_[guid.str()];
  }
  if (n == 1 || n % 100 == 0)
    runtime::log_warn("participant_refused", {{"participant", guid.str()},
                                              {"refusals", n},
                                              {"reason", "authentication failed (Fast DDS logs why)"}});
}

std::string agent_partition(int k) { return "agent." + std::to_string(k); }

int agent_of_partition(const std::string& p) {
  static const std::string prefix = "agent.";
  if (p.size() <= prefix.size() || p.compare(0, prefix.size(), prefix) != 0) return -1;
  int v = 0;
  for (std::size_t i = prefix.size(); i < p.size(); ++i) {
    if (p[i] < '0' || p[i] > '9' || v > 100000000) return -1;
    v = v * 10 + (p[i] - '0');
  }
  return v;
}

int DiscoveryListener::agent_of(const fdds::InstanceHandle_t& handle) const {
  const auto w = find(handle);
  if (!w || w->moved) return -1;
  int agent = -1;
  for (const auto& part : w->partitions) {
    const int n = agent_of_partition(part);
    if (n < 0) continue;
    if (agent >= 0 && n != agent) return -1;  // speaks for two agents: for neither
    agent = n;
  }
  return agent;
}

std::optional<RemoteWriter> DiscoveryListener::find(const fdds::InstanceHandle_t& handle) const {
  std::lock_guard<std::mutex> lk(mu_);
  auto it = writers_.find(handle);
  if (it == writers_.end()) return std::nullopt;
  return it->second;
}

}  // namespace detail

namespace {

/// Whether every transport of `qos` stays on the host: UDPv4 limited to 127.0.0.1 or shared
/// memory (the built-in QoS on dds.interfaces: loopback; the profiles fdpe_participant and
/// fdpe_participant_shm). The builtin transports listen on every interface.
bool loopback_only(const fdds::DomainParticipantQos& qos) {
  bool loopback = !qos.transport().use_builtin_transports && !qos.transport().user_transports.empty();
  for (const auto& t : qos.transport().user_transports) {
    auto udp = std::dynamic_pointer_cast<eprosima::fastdds::rtps::UDPv4TransportDescriptor>(t);
    const bool shm = std::dynamic_pointer_cast<eprosima::fastdds::rtps::SharedMemTransportDescriptor>(t) != nullptr;
    loopback = loopback && (shm || (udp && udp->interfaceWhiteList.size() == 1 && udp->interfaceWhiteList[0] == "127.0.0.1"));
  }
  return loopback;
}

/// Where this participant's traffic can go beyond the host, "" when nowhere: for the one line
/// that refuses a swarm with no security decision.
std::string leaves_the_host(const fdds::DomainParticipantQos& qos, const config::DdsConfig& cfg) {
  if (!loopback_only(qos))
    return cfg.profiles_file.empty() && std::getenv("FASTRTPS_DEFAULT_PROFILES_FILE") == nullptr
               ? std::string("dds.interfaces is all")
               : "participant profile " + cfg.participant_profile + " is not limited to 127.0.0.1";
  auto remote = [](const std::string& a) { return a.compare(0, 4, "127.") != 0; };
  for (const auto& a : cfg.discovery_servers)
    if (remote(a)) return "dds.discovery_servers lists " + a;
  for (const auto& a : cfg.peers)
    if (remote(a)) return "dds.peers lists " + a;
  return {};
}

/// Unicast discovery: metatraffic on one unicast socket (`own`: 127.0.0.1, or 0.0.0.0 for every
/// interface of the host), no multicast, and announcements to every participant id 0..range-1
/// of each of `addresses`. Returns the description the dds_participant line carries.
std::string use_unicast_discovery(fdds::DomainParticipantQos& qos, const std::string& own,
                                  const std::vector<std::string>& addresses, int range) {
  auto& b = qos.wire_protocol().builtin;
  eprosima::fastrtps::rtps::Locator_t self;
  eprosima::fastrtps::rtps::IPLocator::setIPv4(self, own);
  b.metatrafficUnicastLocatorList.clear();
  b.metatrafficUnicastLocatorList.push_back(self);
  b.metatrafficMulticastLocatorList.clear();
  b.initialPeersList.clear();
  std::string list;
  for (const auto& a : addresses) {
    eprosima::fastrtps::rtps::Locator_t peer;
    if (!eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, a))
      throw std::runtime_error("dds.peers: Fast DDS cannot use the address " + a);
    b.initialPeersList.push_back(peer);
    list += (list.empty() ? "" : ",") + a;
  }
  for (auto& t : qos.transport().user_transports)
    if (auto udp = std::dynamic_pointer_cast<eprosima::fastdds::rtps::UDPv4TransportDescriptor>(t)) {
      auto copy = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>(*udp);
      copy->maxInitialPeersRange = static_cast<std::uint32_t>(range);
      t = copy;
    }
  return "unicast to " + list + ", participant ids 0.." + std::to_string(range - 1);
}

/// Turns on the three builtin plugins for `identity`'s files in cfg.security_dir, after checking
/// them. Returns the dds_security log fields.
nlohmann::json apply_security(fdds::DomainParticipantQos& qos, const config::DdsConfig& cfg, const std::string& name,
                              const std::string& identity) {
  if (identity.empty())
    throw std::runtime_error("dds.security is set but participant '" + name + "' has no security identity");
  security::Files f = security::files_of(cfg.security_dir, identity);
  f.passphrase_file = security::passphrase_file_from_environment();
  if (const auto key = security::key_credential_from_environment(); !key.empty()) f.private_key = key;
  const security::Checked c = security::check_participant(f, std::time(nullptr), cfg.domain);
  for (const auto& w : c.warnings) runtime::log_warn("dds_security_warning", {{"identity", identity}, {"problem", w}});
  auto file = [](const std::filesystem::path& p) { return "file://" + std::filesystem::absolute(p).lexically_normal().string(); };
  auto& props = qos.properties().properties();
  auto set = [&](const std::string& k, const std::string& v) { props.emplace_back(k, v); };
  set("dds.sec.auth.plugin", "builtin.PKI-DH");
  set("dds.sec.auth.builtin.PKI-DH.identity_ca", file(f.identity_ca));
  set("dds.sec.auth.builtin.PKI-DH.identity_certificate", file(f.certificate));
  set("dds.sec.auth.builtin.PKI-DH.private_key", file(f.private_key));
  if (!c.key_passphrase.empty()) set("dds.sec.auth.builtin.PKI-DH.password", c.key_passphrase);
  // Read once, when the participant is created: a new CRL takes effect at the next restart.
  if (c.crl_next_update != 0) set("dds.sec.auth.builtin.PKI-DH.identity_crl", file(f.crl));
  set("dds.sec.access.plugin", "builtin.Access-Permissions");
  set("dds.sec.access.builtin.Access-Permissions.permissions_ca", file(f.permissions_ca));
  set("dds.sec.access.builtin.Access-Permissions.governance", file(f.governance));
  set("dds.sec.access.builtin.Access-Permissions.permissions", file(f.permissions));
  set("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
  nlohmann::json out = {{"identity", identity},
                        {"subject", c.subject},
                        {"certificate_expires", security::format_utc(c.not_after)},
                        {"folder", cfg.security_dir}};
  if (c.crl_next_update != 0) out["crl_next_update"] = security::format_utc(c.crl_next_update);
  return out;
}

/// The participant QoS of `cfg` before discovery and security (docs/dds.md, "QoS source"), and
/// where it came from.
fdds::DomainParticipantQos participant_qos(const config::DdsConfig& cfg, std::string& source, bool& profiles_loaded) {
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  fdds::DomainParticipantQos qos;
  const char* env = std::getenv("FASTRTPS_DEFAULT_PROFILES_FILE");
  if (!cfg.profiles_file.empty()) {
    if (!load_profiles_file_once(cfg.profiles_file)) {
      fdds::Log::Flush();  // Fast DDS's reason first, then ours
      throw std::runtime_error("cannot load DDS profiles file " + cfg.profiles_file +
                               " (missing or invalid XML; Fast DDS logs the reason as a fastdds line)");
    }
    if (factory->get_participant_qos_from_profile(cfg.participant_profile, qos) != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error("DDS profiles file " + cfg.profiles_file + " has no participant profile '" +
                               cfg.participant_profile + "'");
    source = cfg.profiles_file;
    profiles_loaded = true;
  } else if (env != nullptr && *env != '\0') {
    if (factory->load_profiles() != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error(std::string("cannot load DDS profiles from $FASTRTPS_DEFAULT_PROFILES_FILE=") + env);
    if (factory->get_participant_qos_from_profile(cfg.participant_profile, qos) != ReturnCode_t::RETCODE_OK) {
      runtime::log_warn("dds_profile_missing", {{"profile", cfg.participant_profile},
                                                {"file", env},
                                                {"using", "the file's default participant profile"}});
      qos = factory->get_default_participant_qos();
    }
    source = std::string("$FASTRTPS_DEFAULT_PROFILES_FILE=") + env;
    profiles_loaded = true;
  } else {
    qos = detail::builtin_participant_qos(cfg);
    source = "built-in";
  }
  return qos;
}

[[noreturn]] void throw_no_decision(const std::string& away) {
  throw SecurityDecisionError("DDS traffic can leave this host (" + away +
                              ") and dds.security is not set: make certificates with `fdpe-swarm certs CONFIG DIR` and "
                              "set dds.security: DIR, or set dds.security: off to run without DDS-Security "
                              "(docs/security.md)");
}

/// Discovery and the security decision (docs/security.md). Returns the discovery description.
/// Fast DDS 2.9.1 races when two receive threads (multicast and unicast metatraffic) process
/// discovery at once under security: SecurityManager::match_builtin_endpoints fills one shared
/// temporary proxy (fixed in 2.9.2, eProsima/Fast-DDS#3373), and a pair of participants then
/// never finishes its authentication handshake (measured: 10 agents, 3 starts in 4 stalled). So
/// secure participants discover over one unicast socket: on one host the loopback ports of every
/// participant id in use; across hosts, every participant id of the hosts in dds.peers.
std::string choose_discovery(fdds::DomainParticipantQos& qos, const config::DdsConfig& cfg, int participant_id) {
  using S = config::DdsConfig::Security;
  const std::string away = leaves_the_host(qos, cfg);
  if (cfg.security == S::kUnset && !away.empty()) throw_no_decision(away);
  if (cfg.security == S::kOff)
    runtime::log_warn("dds_security_off", {{"problem", "dds.security is off: any process that joins DDS domain " +
                                                           std::to_string(cfg.domain) + " can read and forge this swarm's data"},
                                           {"leaves_host", away.empty() ? std::string("no") : away},
                                           {"remedy", "fdpe-swarm certs CONFIG DIR, then dds.security: DIR (docs/security.md)"}});
  // The announcement period over the profile's, and Discovery Servers when listed.
  const std::string described = detail::apply_discovery(qos, cfg);
  const int range = (cfg.local_participants > 0 ? cfg.local_participants : 32) + std::max(participant_id, 0);
  if (!cfg.peers.empty()) return use_unicast_discovery(qos, "0.0.0.0", cfg.peers, range);
  if (cfg.security != S::kOn || !cfg.discovery_servers.empty()) return described;
  if (away.empty()) return "loopback " + use_unicast_discovery(qos, "127.0.0.1", {"127.0.0.1"}, range);
  throw SecurityDecisionError(
      "dds.security over multicast discovery stalls authentication in Fast DDS 2.9.1 (eProsima/Fast-DDS#3373): list "
      "the IPv4 addresses of the swarm's hosts in dds.peers (fdpe-swarm up --hosts and compose do it for you; "
      "docs/security.md)");
}

}  // namespace

void check_security_decision(const config::DdsConfig& cfg, const std::string& away_anyway) {
  if (cfg.security != config::DdsConfig::Security::kUnset) return;
  if (!away_anyway.empty()) throw_no_decision(away_anyway);
  install_log_bridge();
  std::string source;
  bool loaded = false;
  const fdds::DomainParticipantQos qos = participant_qos(cfg, source, loaded);
  const std::string away = leaves_the_host(qos, cfg);
  if (!away.empty()) throw_no_decision(away);
}

Participant::Participant(const config::DdsConfig& cfg, const std::string& name, int participant_id,
                         const std::string& identity)
    : impl_(std::make_unique<Impl>()) {
  impl_->cfg = cfg;
  impl_->name = name;
  install_log_bridge();
  if (cfg.domain < 0 || cfg.domain > 232)
    throw std::runtime_error("dds.domain must be in 0..232 (got " + std::to_string(cfg.domain) + ")");

  fdds::DomainParticipantQos qos = participant_qos(cfg, impl_->qos_source, impl_->profiles_loaded);
  const std::string discovery = choose_discovery(qos, cfg, participant_id);
  nlohmann::json sec = cfg.security == config::DdsConfig::Security::kOff ? "off" : "unset";
  if (cfg.security == config::DdsConfig::Security::kOn) {
    sec = apply_security(qos, cfg, name, identity);
    impl_->identity = identity;
  }
  qos.name(name);
  if (participant_id >= 0) qos.wire_protocol().participant_id = participant_id;

  impl_->participant = fdds::DomainParticipantFactory::get_instance()->create_participant(static_cast<fdds::DomainId_t>(cfg.domain), qos,
                                                   &impl_->discovery, fdds::StatusMask::none());
  if (impl_->participant == nullptr) {
    fdds::Log::Flush();
    throw std::runtime_error("cannot create DDS participant '" + name + "' on domain " + std::to_string(cfg.domain) +
                             " (QoS from " + impl_->qos_source +
                             "): invalid QoS" + (impl_->identity.empty() ? std::string() : ", DDS-Security refused the credentials of " + impl_->identity) +
                             " or no free participant id/ports; Fast DDS logs the reason as a fastdds line");
  }
  runtime::log_info("dds_participant", {{"name", name},
                                        {"domain", cfg.domain},
                                        {"qos_source", impl_->qos_source},
                                        {"discovery", discovery},
                                        {"security", sec},
                                        {"participant_id", qos.wire_protocol().participant_id}});
}

Participant::~Participant() {
  if (impl_ && impl_->participant != nullptr) {
    impl_->participant->set_listener(nullptr);
    impl_->participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(impl_->participant);
    impl_->participant = nullptr;
  }
}

const std::string& Participant::name() const { return impl_->name; }
int Participant::domain() const { return impl_->cfg.domain; }
const std::string& Participant::qos_source() const { return impl_->qos_source; }
const config::DdsConfig& Participant::config() const { return impl_->cfg; }
bool Participant::secure() const { return impl_->cfg.security == config::DdsConfig::Security::kOn; }
void Participant::set_keepalive(double period_s, std::function<void()> ping) {
  impl_->keepalive.set(period_s, std::move(ping));
}

fdds::Topic* Participant::Impl::topic(Endpoint e) {
  std::lock_guard<std::mutex> lk(topics_mu);
  auto it = topics.find(e);
  if (it != topics.end()) return it->second;
  fdds::TypeSupport type;
  switch (e) {
    case Endpoint::kCombine:
    case Endpoint::kVectors: type.reset(new detail::GuardedPubSubType<fdpe::wire::CombineMessagePubSubType>()); break;
    case Endpoint::kTrajectory: type.reset(new detail::GuardedPubSubType<fdpe::wire::TrajectoryPubSubType>()); break;
    case Endpoint::kStatus: type.reset(new detail::GuardedPubSubType<fdpe::wire::AgentStatusPubSubType>()); break;
    case Endpoint::kReference: type.reset(new detail::GuardedPubSubType<fdpe::wire::ReferencePubSubType>()); break;
  }
  if (participant->find_type(type.get_type_name()).empty() &&
      type.register_type(participant) != ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("cannot register DDS type " + type.get_type_name());
  fdds::Topic* t = participant->create_topic(detail::topic_name(e), type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
  if (t == nullptr) throw std::runtime_error(std::string("cannot create DDS topic ") + detail::topic_name(e));
  topics[e] = t;
  return t;
}

const char* Participant::Impl::agent_filter_class() {
  std::lock_guard<std::mutex> lk(topics_mu);
  if (!agent_filter) {
    auto f = std::make_unique<detail::AgentFilterFactory>();
    if (participant->register_content_filter_factory(detail::kAgentFilterClass, f.get()) != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error("cannot register the trajectory content filter");
    agent_filter = std::move(f);
  }
  return detail::kAgentFilterClass;
}

std::string Participant::Impl::unique_filter_name(const std::string& base) {
  std::lock_guard<std::mutex> lk(topics_mu);
  return base + "_filter_" + std::to_string(filter_counter++);
}

fdds::DataWriterQos Participant::Impl::writer_qos(fdds::Publisher* pub, Endpoint e) {
  fdds::DataWriterQos q = detail::builtin_writer_qos(e);
  if (profiles_loaded) {
    fdds::DataWriterQos x;
    if (pub->get_datawriter_qos_from_profile(detail::writer_profile(e), x) == ReturnCode_t::RETCODE_OK)
      q = x;
    else
      runtime::log_debug("dds_profile_missing", {{"profile", detail::writer_profile(e)}, {"using", "built-in"}});
  }
  detail::apply_config(q, e, cfg);
  return q;
}

fdds::DataReaderQos Participant::Impl::reader_qos(fdds::Subscriber* sub, Endpoint e) {
  fdds::DataReaderQos q = detail::builtin_reader_qos(e);
  if (profiles_loaded) {
    fdds::DataReaderQos x;
    if (sub->get_datareader_qos_from_profile(detail::reader_profile(e), x) == ReturnCode_t::RETCODE_OK)
      q = x;
    else
      runtime::log_debug("dds_profile_missing", {{"profile", detail::reader_profile(e)}, {"using", "built-in"}});
  }
  detail::apply_config(q, e, cfg);
  return q;
}

}  // namespace fdpe::dds
