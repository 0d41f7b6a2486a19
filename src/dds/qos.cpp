// The QoS catalogue. Every value here has its twin in config/dds/fdpe-profiles.xml; the
// reasons are in docs/dds.md.
#include <fastdds/rtps/flowcontrol/ThroughputControllerDescriptor.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>

#include <fastdds/rtps/attributes/ServerAttributes.h>

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <cstdint>
#include <memory>
#include <limits>

#include "detail.hpp"

namespace fdpe::dds::detail {

namespace {

constexpr int kCombineDepth = 8;          // rounds of DDS-level repair; the protocol re-requests older ones
constexpr int kMaxInstances = 1024;       // agents per swarm on keyed topics
static_assert(config::kMaxAgents <= kMaxInstances, "the config admits no more agents than the keyed topics hold");
constexpr int kHeartbeatMs = 20;          // combine: reliable repair within tens of ms, not 3 s
constexpr int kDurableHeartbeatMs = 500;  // trajectory/status/reference: latency does not matter,
                                          // and a hub writer with 100 readers must not flood
constexpr int kNackResponseMs = 1;
// Combine readers answer a heartbeat that reveals a gap after 0.5 ms instead of Fast DDS's 5 ms:
// on lossy links each repair waits for it (measured: K=10 over 10 hosts at 20% loss, 57 -> 109
// iterations/s per agent; docs/benchmarks.md).
constexpr double kHeartbeatResponseS = 0.0005;
// The liveliness writer asserts this many times per lease: a neighbour is reported lost only
// when that many assertions in a row are lost (at 40% loss: 1% of the leases, not 6% with 3).
constexpr int kAssertionsPerLease = 5;
constexpr double kLivelinessLeaseS = 5.0;
constexpr double kDiscoveryLeaseS = 3600.0;  // see docs/dds.md: a short lease crashes 2.9 at scale
constexpr std::uint32_t kSocketBufferBytes = 4u << 20;
constexpr const char* kLoopbackOnly = "127.0.0.1";  // the interface white list of the default profile
constexpr unsigned kMutationTries = 250;  // default 100 caps a host at ~100 participants
constexpr std::uint32_t kTrajectoryPeriodMs = 1;  // bound_trajectory_fragments

void keep_last(fdds::HistoryQosPolicy& h, fdds::ResourceLimitsQosPolicy& r, int depth, int instances,
               int allocated) {
  h.kind = fdds::KEEP_LAST_HISTORY_QOS;
  h.depth = depth;
  r.max_instances = instances;
  r.max_samples_per_instance = depth;
  r.max_samples = instances * depth;
  r.allocated_samples = allocated;
  r.extra_samples = 1;
}

}  // namespace

Duration_t to_duration(double seconds) {
  if (!(seconds < 1e9)) return eprosima::fastrtps::c_TimeInfinite;
  if (seconds < 0) seconds = 0;
  const auto whole = static_cast<std::int32_t>(std::floor(seconds));
  const auto nanos = static_cast<std::uint32_t>(std::llround((seconds - whole) * 1e9));
  if (nanos >= 1000000000u) return Duration_t(whole + 1, 0u);
  return Duration_t(whole, nanos);
}

double to_seconds(const Duration_t& d) {
  if (d == eprosima::fastrtps::c_TimeInfinite) return std::numeric_limits<double>::infinity();
  return d.seconds + d.nanosec * 1e-9;
}

const char* topic_name(Endpoint e) {
  switch (e) {
    case Endpoint::kCombine: return "fdpe_combine";
    case Endpoint::kVectors: return "fdpe_vectors";
    case Endpoint::kTrajectory: return "fdpe_trajectory";
    case Endpoint::kStatus: return "fdpe_status";
    case Endpoint::kReference: return "fdpe_reference";
  }
  return "fdpe_unknown";
}

const char* writer_profile(Endpoint e) {
  switch (e) {
    case Endpoint::kCombine: return "fdpe_combine_writer";
    case Endpoint::kVectors: return "fdpe_vectors_writer";
    case Endpoint::kTrajectory: return "fdpe_trajectory_writer";
    case Endpoint::kStatus: return "fdpe_status_writer";
    case Endpoint::kReference: return "fdpe_reference_writer";
  }
  return "fdpe_unknown_writer";
}

const char* reader_profile(Endpoint e) {
  switch (e) {
    case Endpoint::kCombine: return "fdpe_combine_reader";
    case Endpoint::kVectors: return "fdpe_vectors_reader";
    case Endpoint::kTrajectory: return "fdpe_trajectory_reader";
    case Endpoint::kStatus: return "fdpe_status_reader";
    case Endpoint::kReference: return "fdpe_reference_reader";
  }
  return "fdpe_unknown_reader";
}

fdds::DomainParticipantQos builtin_participant_qos(const config::DdsConfig& cfg) {
  fdds::DomainParticipantQos q;
  auto& b = q.wire_protocol().builtin;
  b.discovery_config.leaseDuration = to_duration(kDiscoveryLeaseS);
  b.discovery_config.leaseDuration_announcementperiod = to_duration(cfg.announce_period_s);
  b.discovery_config.initial_announcements.count = 5;
  b.discovery_config.initial_announcements.period = to_duration(0.1);
  b.mutation_tries = kMutationTries;
  // UDPv4 only: shared memory breaks down with 100+ processes on 2 cores (docs/dds.md).
  q.transport().use_builtin_transports = false;
  auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
  // 4 MB socket buffers: default-sized ones overflow by the million in a K=100 swarm on 2 cores.
  udp->sendBufferSize = kSocketBufferBytes;
  udp->receiveBufferSize = kSocketBufferBytes;
  // Loopback only, as the XML profile fdpe_participant: nothing leaves the host by default;
  // dds.interfaces: all as fdpe_participant_lan.
  if (cfg.interfaces == config::DdsConfig::Interfaces::kLoopback) udp->interfaceWhiteList.emplace_back(kLoopbackOnly);
  q.transport().user_transports.push_back(udp);
  return q;
}

std::string apply_discovery(fdds::DomainParticipantQos& qos, const config::DdsConfig& cfg) {
  auto& d = qos.wire_protocol().builtin.discovery_config;
  d.leaseDuration_announcementperiod = to_duration(cfg.announce_period_s);
  if (cfg.discovery_servers.empty()) {
    // Fast DDS itself turns a SIMPLE participant into a client of $ROS_DISCOVERY_SERVER.
    const char* env = std::getenv("ROS_DISCOVERY_SERVER");
    if (d.discoveryProtocol == eprosima::fastrtps::rtps::DiscoveryProtocol_t::SIMPLE && env != nullptr && *env != '\0')
      return std::string("servers from $ROS_DISCOVERY_SERVER=") + env;
    return d.discoveryProtocol == eprosima::fastrtps::rtps::DiscoveryProtocol_t::SIMPLE ? "simple" : "from the profile";
  }
  std::string list;
  for (const auto& s : cfg.discovery_servers) list += (list.empty() ? "" : ";") + s;
  eprosima::fastdds::rtps::RemoteServerList_t servers;
  if (!eprosima::fastdds::rtps::load_environment_server_info(list, servers) || servers.empty())
    throw std::runtime_error("dds.discovery_servers: Fast DDS cannot use the list " + list);
  d.discoveryProtocol = eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT;
  d.m_DiscoveryServers = servers;
  return "servers " + list;
}

// Durability, history, limits, liveliness and memory policy: the same for both ends of a topic
// (the writer adds its liveliness announcement period).
template <typename Qos>
void apply_endpoint_qos(Qos& q, Endpoint e) {
  switch (e) {
    case Endpoint::kCombine:
      // TRANSIENT_LOCAL, not VOLATILE: a VOLATILE writer that already has samples positions a
      // newly matched reader with a GAP, and when that GAP races the reader's own discovery of
      // the writer, Fast DDS 2.9 desynchronises the pair: from then on every sample comes with a
      // GAP over the whole history so far, which the reader walks one sequence number (and one
      // gettid) at a time (eProsima/Fast-DDS#6456). Hellos are written before neighbours match,
      // and a restarted neighbour always matches late, so FDPE hit it: 10 agents slowed from
      // 900 to 15 rounds/s. A late reader now receives the last few samples instead, which the
      // protocol drops as stale or duplicates.
      q.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
      keep_last(q.history(), q.resource_limits(), kCombineDepth, 1, kCombineDepth);
      // Per-writer liveliness (asserted by the exchange, exchange.cpp); requesting MANUAL_BY_TOPIC
      // on the reader too makes 2.9 track each writer's liveliness on its own.
      q.liveliness().kind = fdds::MANUAL_BY_TOPIC_LIVELINESS_QOS;
      q.liveliness().lease_duration = to_duration(kLivelinessLeaseS);
      q.endpoint().history_memory_policy = eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
      break;
    case Endpoint::kVectors:
      // Lockstep vectors (docs/dds.md): the protocol repairs losses and drops what is late, so
      // no DDS-level history beyond a burst, VOLATILE, and no liveliness of their own (the
      // reliable fdpe_combine writer of the same process carries it: a BEST_EFFORT writer sends
      // no heartbeats, so MANUAL_BY_TOPIC would lapse whenever the agent waits).
      q.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
      keep_last(q.history(), q.resource_limits(), kCombineDepth, 1, kCombineDepth);
      q.liveliness().kind = fdds::AUTOMATIC_LIVELINESS_QOS;
      q.liveliness().lease_duration = eprosima::fastrtps::c_TimeInfinite;
      q.endpoint().history_memory_policy = eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
      break;
    case Endpoint::kTrajectory:
      q.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
      keep_last(q.history(), q.resource_limits(), 1, kMaxInstances, 4);
      // Samples can reach 6.4 MB: allocate per sample instead of max-size preallocation.
      q.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
      break;
    case Endpoint::kStatus:
    case Endpoint::kReference:
      q.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
      keep_last(q.history(), q.resource_limits(), 1, kMaxInstances, 16);
      q.endpoint().history_memory_policy = eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
      break;
  }
}

void bound_trajectory_fragments(fdds::DataWriterQos& q) {
  // Fast DDS 2.9 cuts a large sample into fragments that fill a datagram, with no room for
  // inline QoS (RTPSWriter::calculateMaxDataSize: "inlineqos in future"). Writer-side content
  // filtering puts a PID_CONTENT_FILTER_INFO (16 bytes per filtered reader) in every fragment, so
  // once the agents' filters are registered a full fragment no longer fits: the writer logs
  // "Cannot add RTPS submesage to the CDRMessage. Buffer too small" for every try and the agents
  // never get their trajectory (eProsima/Fast-DDS#6017). A trajectory is fragmented from about
  // 1400 transitions; agents that start before the data generator has written hit it. The
  // writer's flow controller bounds the fragments instead (RTPSWriter::getMaxDataSize takes the
  // smaller of it and the message size): 32 KiB per 1 ms period leaves room in a 64 KiB datagram
  // for the filter information of 1024 readers (16.5 KB), and moves 32 MB/s. A flow controller
  // needs ASYNCHRONOUS publication, which changes nothing the data generator relies on: it
  // waits for every agent's confirmation that its data arrived before it leaves.
  q.publish_mode().kind = fdds::ASYNCHRONOUS_PUBLISH_MODE;
  q.throughput_controller(eprosima::fastrtps::rtps::ThroughputControllerDescriptor{kTrajectoryBytesPerPeriod,
                                                                                    kTrajectoryPeriodMs});
}

fdds::DataWriterQos builtin_writer_qos(Endpoint e) {
  fdds::DataWriterQos q;
  q.reliability().kind = e == Endpoint::kVectors ? fdds::BEST_EFFORT_RELIABILITY_QOS : fdds::RELIABLE_RELIABILITY_QOS;
  q.reliability().max_blocking_time = to_duration(1.0);
  q.reliable_writer_qos().times.heartbeatPeriod =
      to_duration((e == Endpoint::kCombine || e == Endpoint::kVectors ? kHeartbeatMs : kDurableHeartbeatMs) * 1e-3);
  q.reliable_writer_qos().times.nackResponseDelay = to_duration(kNackResponseMs * 1e-3);
  q.publish_mode().kind = fdds::SYNCHRONOUS_PUBLISH_MODE;
  q.data_sharing().off();
  apply_endpoint_qos(q, e);
  if (e == Endpoint::kCombine) q.liveliness().announcement_period = to_duration(kLivelinessLeaseS / kAssertionsPerLease);
  if (e == Endpoint::kTrajectory) bound_trajectory_fragments(q);
  return q;
}

fdds::DataReaderQos builtin_reader_qos(Endpoint e) {
  fdds::DataReaderQos q;
  q.reliability().kind = e == Endpoint::kVectors ? fdds::BEST_EFFORT_RELIABILITY_QOS : fdds::RELIABLE_RELIABILITY_QOS;
  if (e == Endpoint::kCombine) q.reliable_reader_qos().times.heartbeatResponseDelay = to_duration(kHeartbeatResponseS);
  q.data_sharing().off();
  apply_endpoint_qos(q, e);
  return q;
}

void apply_config(fdds::DataWriterQos& qos, Endpoint e, const config::DdsConfig& cfg) {
  // Only the latency-critical combine writer: the durable topics' writers (the data generator's
  // have 100+ readers each) keep their slower profile heartbeat.
  if (e == Endpoint::kCombine && cfg.heartbeat_ms > 0)
    qos.reliable_writer_qos().times.heartbeatPeriod = to_duration(cfg.heartbeat_ms * 1e-3);
  if (e == Endpoint::kCombine && cfg.liveliness_lease_s > 0) {
    qos.liveliness().lease_duration = to_duration(cfg.liveliness_lease_s);
    // The writer must assert well within its lease, or readers see it flap.
    qos.liveliness().announcement_period = to_duration(cfg.liveliness_lease_s / kAssertionsPerLease);
  }
}

void apply_config(fdds::DataReaderQos& qos, Endpoint e, const config::DdsConfig& cfg) {
  // Requested lease >= offered lease, or the endpoints do not match.
  if (e == Endpoint::kCombine && cfg.liveliness_lease_s > 0)
    qos.liveliness().lease_duration = to_duration(cfg.liveliness_lease_s);
}

}  // namespace fdpe::dds::detail
