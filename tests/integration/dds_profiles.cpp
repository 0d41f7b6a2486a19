// config/dds/fdpe-profiles.xml and the built-in QoS of src/dds/qos.cpp must describe the same
// endpoints, so that a swarm behaves the same with or without the XML file. Also: loading
// errors are one-line std::runtime_errors, and DdsConfig overrides the profile.
#include <gtest/gtest.h>

#include <sstream>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>

#include <cstdlib>
#include <stdexcept>
#include <string>
#include <unistd.h>

#include "detail.hpp"  // src/dds: internal QoS catalogue and entities
#include "fdpe/dds/participant.hpp"

#include "../support/process.hpp"  // fdpe::test::unique_domain: a host-wide locked DDS domain

namespace {

namespace fdds = eprosima::fastdds::dds;
constexpr std::uint32_t kXmlSocketBuffer = 4194304;  // <sendBufferSize>/<receiveBufferSize> in the XML
using fdpe::dds::detail::Endpoint;
using fdpe::dds::detail::ReturnCode_t;

const Endpoint kAll[] = {Endpoint::kCombine, Endpoint::kTrajectory, Endpoint::kStatus, Endpoint::kReference,
                         Endpoint::kVectors};

fdpe::config::DdsConfig test_config() {
  fdpe::config::DdsConfig cfg;
  cfg.domain = fdpe::test::unique_domain();
  cfg.profiles_file = FDPE_DDS_PROFILES;
  return cfg;
}

void expect_same(const fdds::ResourceLimitsQosPolicy& a, const fdds::ResourceLimitsQosPolicy& b) {
  EXPECT_EQ(a.max_samples, b.max_samples);
  EXPECT_EQ(a.max_instances, b.max_instances);
  EXPECT_EQ(a.max_samples_per_instance, b.max_samples_per_instance);
  EXPECT_EQ(a.allocated_samples, b.allocated_samples);
  EXPECT_EQ(a.extra_samples, b.extra_samples);
}

void expect_same(const fdds::DataWriterQos& x, const fdds::DataWriterQos& b) {
  EXPECT_EQ(x.reliability().kind, b.reliability().kind);
  EXPECT_EQ(x.reliability().max_blocking_time, b.reliability().max_blocking_time);
  EXPECT_EQ(x.durability().kind, b.durability().kind);
  EXPECT_EQ(x.history().kind, b.history().kind);
  EXPECT_EQ(x.history().depth, b.history().depth);
  expect_same(x.resource_limits(), b.resource_limits());
  EXPECT_EQ(x.liveliness().kind, b.liveliness().kind);
  EXPECT_EQ(x.liveliness().lease_duration, b.liveliness().lease_duration);
  EXPECT_EQ(x.liveliness().announcement_period, b.liveliness().announcement_period);
  EXPECT_EQ(x.publish_mode().kind, b.publish_mode().kind);
  EXPECT_EQ(x.throughput_controller().bytesPerPeriod, b.throughput_controller().bytesPerPeriod);
  EXPECT_EQ(x.throughput_controller().periodMillisecs, b.throughput_controller().periodMillisecs);
  EXPECT_EQ(x.data_sharing().kind(), b.data_sharing().kind());
  EXPECT_EQ(x.reliable_writer_qos().times.heartbeatPeriod, b.reliable_writer_qos().times.heartbeatPeriod);
  EXPECT_EQ(x.reliable_writer_qos().times.nackResponseDelay, b.reliable_writer_qos().times.nackResponseDelay);
  EXPECT_EQ(x.endpoint().history_memory_policy, b.endpoint().history_memory_policy);
}

void expect_same(const fdds::DataReaderQos& x, const fdds::DataReaderQos& b) {
  EXPECT_EQ(x.reliability().kind, b.reliability().kind);
  EXPECT_EQ(x.durability().kind, b.durability().kind);
  EXPECT_EQ(x.history().kind, b.history().kind);
  EXPECT_EQ(x.history().depth, b.history().depth);
  expect_same(x.resource_limits(), b.resource_limits());
  EXPECT_EQ(x.liveliness().kind, b.liveliness().kind);
  EXPECT_EQ(x.liveliness().lease_duration, b.liveliness().lease_duration);
  EXPECT_EQ(x.data_sharing().kind(), b.data_sharing().kind());
  EXPECT_EQ(x.endpoint().history_memory_policy, b.endpoint().history_memory_policy);
  EXPECT_EQ(x.reliable_reader_qos().times.heartbeatResponseDelay, b.reliable_reader_qos().times.heartbeatResponseDelay);
}

TEST(DdsProfiles, XmlMatchesBuiltInQos) {
  auto cfg = test_config();
  fdpe::dds::Participant p(cfg, "profiles-test");  // loads the XML
  EXPECT_EQ(p.qos_source(), FDPE_DDS_PROFILES);

  fdds::DomainParticipantQos xml;
  ASSERT_EQ(fdds::DomainParticipantFactory::get_instance()->get_participant_qos_from_profile("fdpe_participant", xml),
            ReturnCode_t::RETCODE_OK);
  const auto built = fdpe::dds::detail::builtin_participant_qos(fdpe::config::DdsConfig{});
  const auto& xd = xml.wire_protocol().builtin.discovery_config;
  const auto& bd = built.wire_protocol().builtin.discovery_config;
  EXPECT_EQ(xd.leaseDuration, bd.leaseDuration);
  EXPECT_EQ(xd.leaseDuration_announcementperiod, bd.leaseDuration_announcementperiod);
  EXPECT_EQ(xd.initial_announcements.count, bd.initial_announcements.count);
  EXPECT_EQ(xd.initial_announcements.period, bd.initial_announcements.period);
  EXPECT_EQ(xml.wire_protocol().builtin.mutation_tries, built.wire_protocol().builtin.mutation_tries);
  EXPECT_EQ(xml.transport().use_builtin_transports, built.transport().use_builtin_transports);
  ASSERT_EQ(xml.transport().user_transports.size(), built.transport().user_transports.size());
  for (std::size_t i = 0; i < xml.transport().user_transports.size(); ++i) {
    using Udp = eprosima::fastdds::rtps::UDPv4TransportDescriptor;
    const auto* x = dynamic_cast<const Udp*>(xml.transport().user_transports[i].get());
    const auto* b = dynamic_cast<const Udp*>(built.transport().user_transports[i].get());
    ASSERT_NE(x, nullptr);
    ASSERT_NE(b, nullptr);
    EXPECT_EQ(x->sendBufferSize, b->sendBufferSize);
    EXPECT_EQ(x->receiveBufferSize, b->receiveBufferSize);
    // Loopback only in both: a default swarm sends nothing off the host.
    EXPECT_EQ(x->interfaceWhiteList, std::vector<std::string>{"127.0.0.1"});
    EXPECT_EQ(b->interfaceWhiteList, std::vector<std::string>{"127.0.0.1"});
  }
  // The LAN and shared-memory variants differ only in their transports: every interface, or
  // shared memory plus loopback UDP.
  fdds::DomainParticipantQos lan, shm;
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  ASSERT_EQ(factory->get_participant_qos_from_profile("fdpe_participant_lan", lan), ReturnCode_t::RETCODE_OK);
  ASSERT_EQ(factory->get_participant_qos_from_profile("fdpe_participant_shm", shm), ReturnCode_t::RETCODE_OK);
  for (const auto* v : {&lan, &shm}) {
    EXPECT_FALSE(v->transport().use_builtin_transports);
    EXPECT_EQ(v->wire_protocol().builtin.discovery_config.leaseDuration, bd.leaseDuration);
    EXPECT_EQ(v->wire_protocol().builtin.mutation_tries, built.wire_protocol().builtin.mutation_tries);
  }
  // dds.interfaces: all gives the built-in QoS the LAN profile's transport.
  fdpe::config::DdsConfig all;
  all.interfaces = fdpe::config::DdsConfig::Interfaces::kAll;
  const auto built_all = fdpe::dds::detail::builtin_participant_qos(all);
  ASSERT_EQ(built_all.transport().user_transports.size(), 1u);
  EXPECT_TRUE(dynamic_cast<const eprosima::fastdds::rtps::UDPv4TransportDescriptor&>(
                  *built_all.transport().user_transports[0]).interfaceWhiteList.empty());
  ASSERT_EQ(lan.transport().user_transports.size(), 1u);
  const auto* lan_udp = dynamic_cast<const eprosima::fastdds::rtps::UDPv4TransportDescriptor*>(
      lan.transport().user_transports[0].get());
  ASSERT_NE(lan_udp, nullptr);
  EXPECT_TRUE(lan_udp->interfaceWhiteList.empty());
  EXPECT_EQ(lan_udp->receiveBufferSize, kXmlSocketBuffer);
  ASSERT_EQ(shm.transport().user_transports.size(), 2u);
  EXPECT_NE(dynamic_cast<const eprosima::fastdds::rtps::SharedMemTransportDescriptor*>(
                shm.transport().user_transports[0].get()),
            nullptr);

  auto* dp = p.impl().participant;
  auto* pub = dp->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  auto* sub = dp->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  for (Endpoint e : kAll) {
    SCOPED_TRACE(fdpe::dds::detail::topic_name(e));
    fdds::DataWriterQos wq;
    ASSERT_EQ(pub->get_datawriter_qos_from_profile(fdpe::dds::detail::writer_profile(e), wq),
              ReturnCode_t::RETCODE_OK);
    expect_same(wq, fdpe::dds::detail::builtin_writer_qos(e));
    fdds::DataReaderQos rq;
    ASSERT_EQ(sub->get_datareader_qos_from_profile(fdpe::dds::detail::reader_profile(e), rq),
              ReturnCode_t::RETCODE_OK);
    expect_same(rq, fdpe::dds::detail::builtin_reader_qos(e));

    // Both variants are consistent: Fast DDS creates the endpoints.
    auto* topic = p.impl().topic(e);
    for (const auto& q : {wq, fdpe::dds::detail::builtin_writer_qos(e)}) {
      auto* w = pub->create_datawriter(topic, q);
      ASSERT_NE(w, nullptr);
      pub->delete_datawriter(w);
    }
    for (const auto& q : {rq, fdpe::dds::detail::builtin_reader_qos(e)}) {
      auto* r = sub->create_datareader(topic, q);
      ASSERT_NE(r, nullptr);
      sub->delete_datareader(r);
    }
  }
}

TEST(DdsProfiles, ConfigOverridesProfile) {
  auto cfg = test_config();
  cfg.heartbeat_ms = 7;
  cfg.liveliness_lease_s = 1.5;
  cfg.announce_period_s = 0.75;
  fdpe::dds::Participant p(cfg, "override-test");
  EXPECT_EQ(p.impl().participant->get_qos().wire_protocol().builtin.discovery_config.leaseDuration_announcementperiod,
            fdpe::dds::detail::to_duration(0.75));
  auto* pub = p.impl().participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  auto* sub = p.impl().participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  const auto wq = p.impl().writer_qos(pub, Endpoint::kCombine);
  EXPECT_EQ(wq.reliable_writer_qos().times.heartbeatPeriod, fdpe::dds::detail::to_duration(0.007));
  EXPECT_EQ(wq.liveliness().lease_duration, fdpe::dds::detail::to_duration(1.5));
  EXPECT_EQ(wq.liveliness().announcement_period, fdpe::dds::detail::to_duration(0.3));  // 5 per lease
  EXPECT_EQ(p.impl().reader_qos(sub, Endpoint::kCombine).liveliness().lease_duration,
            fdpe::dds::detail::to_duration(1.5));
  // The durable topics keep their own, slower heartbeat.
  EXPECT_EQ(p.impl().writer_qos(pub, Endpoint::kStatus).reliable_writer_qos().times.heartbeatPeriod,
            fdpe::dds::detail::to_duration(0.5));
}

TEST(DdsProfiles, BuiltInWithoutXml) {
  auto cfg = test_config();
  cfg.profiles_file.clear();
  if (std::getenv("FASTRTPS_DEFAULT_PROFILES_FILE") != nullptr) GTEST_SKIP() << "FASTRTPS_DEFAULT_PROFILES_FILE is set";
  fdpe::dds::Participant p(cfg, "builtin-test");
  EXPECT_EQ(p.qos_source(), "built-in");
}

// The security decision (docs/security.md): the one-host profiles (loopback UDP, shared memory)
// need none; a profile on every interface, or a remote peer, is refused before the participant
// exists unless dds.security is decided; off runs.
TEST(DdsProfiles, OnlyTrafficThatCanLeaveTheHostNeedsASecurityDecision) {
  using S = fdpe::config::DdsConfig::Security;
  for (const std::string profile : {"fdpe_participant", "fdpe_participant_shm"}) {
    auto cfg = test_config();
    cfg.participant_profile = profile;
    EXPECT_NO_THROW(fdpe::dds::check_security_decision(cfg)) << profile;
    EXPECT_NO_THROW(fdpe::dds::Participant(cfg, "one-host")) << profile;
  }
  auto lan = test_config();
  lan.participant_profile = "fdpe_participant_lan";
  try {
    fdpe::dds::Participant p(lan, "lan");
    FAIL() << "a LAN participant without a security decision";
  } catch (const fdpe::dds::SecurityDecisionError& e) {
    EXPECT_NE(std::string(e.what()).find("participant profile fdpe_participant_lan is not limited to 127.0.0.1"),
              std::string::npos) << e.what();
  }
  auto peer = test_config();
  peer.peers = {"127.0.0.1", "10.9.9.9"};
  EXPECT_THROW(fdpe::dds::check_security_decision(peer), fdpe::dds::SecurityDecisionError);
  EXPECT_THROW(fdpe::dds::check_security_decision(test_config(), "fdpe-swarm up --hosts 2"), fdpe::dds::SecurityDecisionError);
  lan.security = S::kOff;
  EXPECT_NO_THROW(fdpe::dds::Participant(lan, "lan-off"));
}

TEST(DdsProfiles, LoadErrorsAreOneLineRuntimeErrors) {
  auto cfg = test_config();
  cfg.profiles_file = "/nonexistent/fdpe-profiles.xml";
  try {
    fdpe::dds::Participant p(cfg, "bad");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("/nonexistent/fdpe-profiles.xml"), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  cfg = test_config();
  cfg.participant_profile = "no_such_profile";
  try {
    fdpe::dds::Participant p(cfg, "bad");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_profile"), std::string::npos) << e.what();
  }
  cfg = test_config();
  cfg.domain = 400;
  EXPECT_THROW(fdpe::dds::Participant(cfg, "bad"), std::runtime_error);
}

}  // namespace

// dds.discovery_servers: every participant is a Discovery Server client of each listed server,
// entry i being server id i (fast-discovery-server -i i, its GUID prefix 44.53.<i>.5f...).
TEST(DdsProfiles, DiscoveryServersMakeEveryParticipantAClientOfEach) {
  auto cfg = test_config();
  cfg.discovery_servers = {"127.0.0.1:15811", "127.0.0.1"};
  fdpe::dds::Participant p(cfg, "client-test");
  const auto& d = p.impl().participant->get_qos().wire_protocol().builtin.discovery_config;
  EXPECT_EQ(d.discoveryProtocol, eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT);
  ASSERT_EQ(d.m_DiscoveryServers.size(), 2u);
  std::vector<std::string> prefixes, ports;
  for (const auto& srv : d.m_DiscoveryServers) {
    std::ostringstream g;
    g << srv.guidPrefix;
    prefixes.push_back(g.str());
    ASSERT_FALSE(srv.metatrafficUnicastLocatorList.empty());
    ports.push_back(std::to_string(srv.metatrafficUnicastLocatorList.begin()->port));
  }
  EXPECT_EQ(prefixes, (std::vector<std::string>{"44.53.00.5f.45.50.52.4f.53.49.4d.41", "44.53.01.5f.45.50.52.4f.53.49.4d.41"}));
  EXPECT_EQ(ports, (std::vector<std::string>{"15811", "11811"}));
}

// With no dds.discovery_servers, $ROS_DISCOVERY_SERVER (the ROS 2 convention) is honoured by
// Fast DDS itself for SIMPLE participants; the log line says so. dds.discovery_servers wins.
TEST(DdsProfiles, RosDiscoveryServerIsReportedAndTheYamlListWins) {
  auto cfg = test_config();
  ::setenv("ROS_DISCOVERY_SERVER", "127.0.0.1:15812", 1);
  fdds::DomainParticipantQos q = fdpe::dds::detail::builtin_participant_qos(cfg);
  EXPECT_EQ(fdpe::dds::detail::apply_discovery(q, cfg), "servers from $ROS_DISCOVERY_SERVER=127.0.0.1:15812");
  EXPECT_EQ(q.wire_protocol().builtin.discovery_config.discoveryProtocol,
            eprosima::fastrtps::rtps::DiscoveryProtocol_t::SIMPLE);  // Fast DDS converts it at creation
  cfg.discovery_servers = {"127.0.0.1:15813"};
  EXPECT_EQ(fdpe::dds::detail::apply_discovery(q, cfg), "servers 127.0.0.1:15813");
  EXPECT_EQ(q.wire_protocol().builtin.discovery_config.discoveryProtocol,
            eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT);
  ::unsetenv("ROS_DISCOVERY_SERVER");
  fdds::DomainParticipantQos plain = fdpe::dds::detail::builtin_participant_qos(test_config());
  EXPECT_EQ(fdpe::dds::detail::apply_discovery(plain, test_config()), "simple");
}
