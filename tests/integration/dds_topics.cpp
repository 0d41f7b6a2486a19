// In-process tests of fdpe_dds over real Fast DDS participants (two per test, one domain per
// test process): the exchange over the wire (handshake, checks on incoming messages written by a
// raw foreign writer, replay mismatch, configuration mismatch, stop, timeout), the CDR round trip
// of the wire type, and the trajectory, status and reference topics including late joiners and
// malformed samples. Malformed samples are written with raw Fast DDS
// writers of the generated types, which is why this test links fdpe_idl.
#include <gtest/gtest.h>
#include <fastdds/dds/log/Log.hpp>

#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastrtps/attributes/LibrarySettingsAttributes.h>
#include <fastrtps/xmlparser/XMLProfileManager.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <thread>
#include <vector>
#include <sys/syscall.h>
#include <unistd.h>

#include <nlohmann/json.hpp>
#include "detail.hpp"  // src/dds: internal QoS catalogue and entities
#include "fdpe/core/errors.hpp"
#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/dds/trajectory.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpePubSubTypes.h"

#include "../support/process.hpp"  // fdpe::test::unique_domain: a host-wide locked DDS domain

namespace {

namespace fdds = eprosima::fastdds::dds;
using fdpe::core::ExchangeStatus;
using fdpe::core::IterationTag;
using fdpe::dds::detail::Endpoint;

/// A fresh domain (unique_domain) for each test: no other test process can match our endpoints.
fdpe::config::DdsConfig test_config() {
  fdpe::config::DdsConfig cfg;
  cfg.domain = fdpe::test::unique_domain();
  cfg.iteration_timeout_s = 20;
  cfg.log_interval_s = 0.5;
  cfg.profiles_file = FDPE_DDS_PROFILES;
  return cfg;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

bool same_bits(const std::vector<double>& a, const double* b) {
  return std::memcmp(a.data(), b, a.size() * sizeof(double)) == 0;
}

/// A raw writer of CombineMessage in partition "agent.<as_agent>" (plus a raw reader in
/// "agent.<listen_to>"): a foreign implementation speaking FDPE's wire protocol by hand, to
/// check what the exchange accepts and refuses.
class FakeNeighbour {
 public:
  FakeNeighbour(fdpe::dds::Participant& p, int as_agent, int listen_to) : p_(p.impl()) {
    fdds::PublisherQos pq;
    pq.partition().push_back(("agent." + std::to_string(as_agent)).c_str());
    pub_ = p_.participant->create_publisher(pq);
    writer_ = pub_->create_datawriter(p_.topic(Endpoint::kCombine),
                                      fdpe::dds::detail::builtin_writer_qos(Endpoint::kCombine), &listener_,
                                      fdds::StatusMask::publication_matched());
    fdds::SubscriberQos sq;
    sq.partition().push_back(("agent." + std::to_string(listen_to)).c_str());
    sub_ = p_.participant->create_subscriber(sq);
    reader_ = sub_->create_datareader(p_.topic(Endpoint::kCombine),
                                      fdpe::dds::detail::builtin_reader_qos(Endpoint::kCombine));
  }
  ~FakeNeighbour() {
    if (writer_ != nullptr) drop_writer();
    if (reader_ != nullptr) sub_->delete_datareader(reader_);
    p_.participant->delete_subscriber(sub_);
    p_.participant->delete_publisher(pub_);
  }
  FakeNeighbour(const FakeNeighbour&) = delete;
  FakeNeighbour& operator=(const FakeNeighbour&) = delete;
  bool ok() const { return writer_ != nullptr && reader_ != nullptr; }
  bool wait_writer_matched(double timeout_s) {
    fdpe::dds::detail::Keepalive none;
    return fdpe::dds::detail::wait_logged(
        signals_, none, timeout_s, 0, {}, [&] { return signals_.writer_matched >= 1; }, [] {});
  }
  /// The round number is what the receiver reads; the fakes number rounds as the tests' sessions
  /// do (one run of one epoch: the round is the iteration, kRoundsPerEpoch per epoch past it).
  static constexpr std::int64_t kRoundsPerEpoch = 1000;
  static fdpe::wire::CombineMessage message(int agent, const std::string& run_id, std::uint64_t incarnation,
                                            const IterationTag& t) {
    fdpe::wire::CombineMessage m;
    m.agent(agent);
    m.run_id(run_id);
    m.round(t.epoch * kRoundsPerEpoch + t.iteration);
    m.run(t.run);
    m.epoch(t.epoch);
    m.iteration(t.iteration);
    m.kind(fdpe::wire::VECTOR);
    m.incarnation(incarnation);
    m.target(-1);
    m.cause(-1);
    return m;
  }
  void write(fdpe::wire::CombineMessage& m) { ASSERT_TRUE(writer_->write(&m)); }
  void vector(int agent, const std::string& run_id, std::uint64_t incarnation, const IterationTag& t,
              const std::vector<double>& phi) {
    auto m = message(agent, run_id, incarnation, t);
    m.phi(phi);
    write(m);
  }
  /// A hello that says it has heard `heard` (an agent and its incarnation).
  void hello(int agent, const std::string& run_id, std::uint64_t incarnation, std::uint64_t fingerprint,
             int heard_agent, std::uint64_t heard_incarnation) {
    auto m = message(agent, run_id, incarnation, {0, 0, 0});
    m.kind(fdpe::wire::HELLO);
    m.fingerprint(fingerprint);
    m.protocol(fdpe::net::kProtocolVersion);
    m.phase(fdpe::wire::RUNNING);
    fdpe::wire::PeerRef r;
    r.agent(heard_agent);
    r.incarnation(heard_incarnation);
    r.phase(fdpe::wire::STARTING);
    m.heard().push_back(r);
    write(m);
  }
  void drop_writer() {
    writer_->set_listener(nullptr);
    pub_->delete_datawriter(writer_);
    writer_ = nullptr;
  }

 private:
  fdpe::dds::Participant::Impl& p_;
  fdpe::dds::detail::Signals signals_;
  fdpe::dds::detail::WriterListener listener_{signals_};
  fdds::Publisher* pub_ = nullptr;
  fdds::DataWriter* writer_ = nullptr;
  fdds::Subscriber* sub_ = nullptr;
  fdds::DataReader* reader_ = nullptr;
};

std::vector<double> vec(double base) { return {base, base + 1, base + 2, -0.0, 1e-310, base * 1e300}; }

fdpe::dds::ExchangeSession session(int agent, std::vector<int> neighbours, std::int32_t rounds = 100,
                                   std::uint64_t fingerprint = 42) {
  fdpe::dds::ExchangeSession s;
  s.agent = agent;
  s.neighbours = std::move(neighbours);
  s.dim = 6;
  s.run_id = "run-a";
  s.incarnation = fdpe::net::make_incarnation(0, static_cast<std::uint32_t>(agent + 100));
  s.fingerprint = fingerprint;
  s.schedule = fdpe::core::RoundSchedule{1, 1, rounds};
  return s;
}

TEST(DdsExchange, ForeignMessagesAreCheckedAndOnlyTheNeighboursVectorsCount) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "agent-under-test");
  fdpe::dds::Participant pb(cfg, "fake-neighbour");
  const auto me = session(0, {1}, 1000);
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, me);
  FakeNeighbour fake(pb, 1, 0);
  ASSERT_TRUE(fake.ok());
  ASSERT_TRUE(fake.wait_writer_matched(20));
  const std::uint64_t inc = fdpe::net::make_incarnation(0, 7);
  // The handshake by hand: the fake has heard agent 0's incarnation.
  fake.hello(1, "run-a", inc, me.fingerprint, 0, me.incarnation);
  ASSERT_EQ(ex.start({0, 0, 0}), ExchangeStatus::kOk);

  const IterationTag t0{0, 0, 0}, t1{0, 0, 1}, t2{0, 0, 2};
  fake.vector(1, "run-a", inc, t0, vec(1));
  fake.vector(1, "run-b", inc, t0, vec(100));                                    // wrong run_id
  fake.vector(5, "run-a", inc, t0, vec(200));                                    // another agent's id in agent 1's partition
  fake.vector(1, "run-a", inc, t0, {1, 2, 3, 4, 5});                             // wrong length
  fake.vector(1, "run-a", inc, t0, {1, 2, std::nan(""), 4, 5, 6});               // non-finite
  fake.vector(1, "run-a", inc, t0, {1, 2, 3, 4, 5, std::numeric_limits<double>::infinity()});
  fake.vector(1, "run-a", inc, {0, 0, 500}, vec(9));                             // far future: outside the window
  fake.vector(1, "run-a", inc, {0, 3, 0}, vec(9));                               // not a round of the schedule
  fake.vector(1, "run-a", inc, t0, vec(1));                                      // duplicate, same bits
  fake.vector(1, "run-a", inc - 1, t1, vec(50));                                 // an older incarnation
  fake.vector(1, "run-a", inc, t1, vec(2));                                      // early: kept for its round
  const std::vector<const double*>* out = nullptr;
  ex.publish(t0, vec(-1));
  ASSERT_EQ(ex.collect(t0, out), ExchangeStatus::kOk);
  ASSERT_EQ(out->size(), 1u);
  EXPECT_TRUE(same_bits(vec(1), (*out)[0]));
  ex.publish(t1, vec(-2));
  ASSERT_EQ(ex.collect(t1, out), ExchangeStatus::kOk);
  EXPECT_TRUE(same_bits(vec(2), (*out)[0]));  // -0.0, a subnormal and 1e300 arrive bit for bit

  fake.vector(1, "run-a", inc, t0, vec(1));  // a replay of round 0, checked against what was received
  fake.vector(1, "run-a", inc, t2, vec(3));
  ex.publish(t2, vec(-3));
  ASSERT_EQ(ex.collect(t2, out), ExchangeStatus::kOk);
  const auto& c = ex.protocol().counters();  // t2 came last: everything before it was processed
  EXPECT_EQ(c.rejected + ex.transport_rejected(), 7u) << "run_id, agent 5, length, NaN, inf, bad tag, old incarnation";
  EXPECT_EQ(c.outside_window, 1u);
  EXPECT_EQ(c.duplicates, 2u);
  EXPECT_EQ(c.accepted, 3u);
  EXPECT_EQ(c.replay_mismatches, 0u);
  EXPECT_EQ(c.published, 3u);

  // A replay with other bits is an integrity error: the next collect fails with kFailed.
  fake.vector(1, "run-a", inc, t1, vec(2.5));
  const IterationTag t3{0, 0, 3};
  fake.vector(1, "run-a", inc, t3, vec(4));
  ex.publish(t3, vec(-4));
  EXPECT_EQ(ex.collect(t3, out), ExchangeStatus::kFailed);
  EXPECT_EQ(ex.protocol().failure(), fdpe::net::PeerProtocol::Failure::kReplayMismatch);
  EXPECT_EQ(ex.protocol().counters().replay_mismatches, 1u);
}

TEST(DdsExchange, TwoExchangesHandshakeExchangeAndFinish) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "a");
  fdpe::dds::Participant pb(cfg, "b");
  constexpr int kRounds = 50;
  fdpe::dds::DdsNeighbourExchange a(pa, cfg, session(0, {1}, kRounds));
  fdpe::dds::DdsNeighbourExchange b(pb, cfg, session(1, {0}, kRounds));
  auto drive = [](fdpe::dds::DdsNeighbourExchange& ex, int me, int& mismatches) {
    if (ex.start({0, 0, 0}) != ExchangeStatus::kOk) return ExchangeStatus::kTimeout;
    const std::vector<const double*>* out = nullptr;
    for (int i = 0; i < kRounds; ++i) {
      ex.publish({0, 0, i}, vec(i * 10 + me));
      const auto st = ex.collect({0, 0, i}, out);
      if (st != ExchangeStatus::kOk) return st;
      if (!same_bits(vec(i * 10 + (1 - me)), (*out)[0])) ++mismatches;
    }
    return ex.finish();
  };
  int ma = 0, mb = 0;
  ExchangeStatus sb = ExchangeStatus::kPending;
  std::thread tb([&] { sb = drive(b, 1, mb); });
  const ExchangeStatus sa = drive(a, 0, ma);
  tb.join();
  EXPECT_EQ(sa, ExchangeStatus::kOk);
  EXPECT_EQ(sb, ExchangeStatus::kOk);
  EXPECT_EQ(ma + mb, 0);
  EXPECT_EQ(a.protocol().counters().replay_mismatches + b.protocol().counters().replay_mismatches, 0u);
}

/// Two exchanges, agents 0 and 1 of one edge, over DDS: both handshakes, run side by side, and
/// what each protocol says went wrong.
struct Refusal {
  ExchangeStatus a, b;
  fdpe::net::PeerProtocol::Failure fa, fb;
};
Refusal handshake_of(const fdpe::dds::ExchangeSession& session_a, const fdpe::dds::ExchangeSession& session_b) {
  auto cfg = test_config();
  cfg.start_timeout_s = 30;
  fdpe::dds::Participant pa(cfg, "a");
  fdpe::dds::Participant pb(cfg, "b");
  fdpe::dds::DdsNeighbourExchange a(pa, cfg, session_a);
  fdpe::dds::DdsNeighbourExchange b(pb, cfg, session_b);
  ExchangeStatus sb = ExchangeStatus::kPending;
  std::thread tb([&] { sb = b.start({0, 0, 0}); });
  const ExchangeStatus sa = a.start({0, 0, 0});
  tb.join();
  return {sa, sb, a.protocol().failure(), b.protocol().failure()};
}

TEST(DdsExchange, AnotherConfigurationIsRefusedAtTheHandshake) {
  const Refusal r = handshake_of(session(0, {1}, 10, 42), session(1, {0}, 10, 43));
  EXPECT_EQ(r.a, ExchangeStatus::kFailed);
  EXPECT_EQ(r.b, ExchangeStatus::kFailed);
  EXPECT_EQ(r.fa, fdpe::net::PeerProtocol::Failure::kConfigMismatch);
}

// The protocol version travels in the hello over DDS: a neighbour that speaks another one is
// refused at the handshake (the agent then exits 2).
TEST(DdsExchange, AnotherProtocolVersionIsRefusedAtTheHandshake) {
  auto other = session(1, {0}, 10, 42);
  other.protocol = fdpe::net::kProtocolVersion + 1;
  const Refusal r = handshake_of(session(0, {1}, 10, 42), other);
  EXPECT_EQ(r.a, ExchangeStatus::kFailed);
  EXPECT_EQ(r.b, ExchangeStatus::kFailed);
  EXPECT_EQ(r.fa, fdpe::net::PeerProtocol::Failure::kProtocolMismatch);
  EXPECT_EQ(r.fb, fdpe::net::PeerProtocol::Failure::kProtocolMismatch);
}

TEST(DdsExchange, AStopWakesTheHandshakeAndCollectAtOnce) {
  auto cfg = test_config();
  cfg.start_timeout_s = 600;
  cfg.iteration_timeout_s = 600;
  fdpe::dds::Participant pa(cfg, "agent-under-test");
  fdpe::core::StopSource stop;
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, session(0, {1}), stop.token());
  std::thread stopper([&] { stop.request_stop(); });
  EXPECT_EQ(ex.start({0, 0, 0}), ExchangeStatus::kStopped);  // nobody to meet: only the stop ends it
  stopper.join();
  const std::vector<const double*>* out = nullptr;
  ex.publish({0, 0, 0}, vec(1));
  EXPECT_EQ(ex.collect({0, 0, 0}, out), ExchangeStatus::kStopped);
  EXPECT_EQ(ex.finish(), ExchangeStatus::kStopped);
}

TEST(DdsExchange, AHandshakeWithNobodyTimesOutNamingTheNeighbour) {
  auto cfg = test_config();
  cfg.start_timeout_s = 0.5;
  fdpe::dds::Participant pa(cfg, "alone");
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, session(0, {1, 3}));
  EXPECT_EQ(ex.start({0, 0, 0}), ExchangeStatus::kTimeout);
  EXPECT_EQ(ex.protocol().lost_agent(), 1);
}

TEST(DdsExchange, ValidatesArguments) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "args");
  auto bad = session(0, {2, 1});
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, bad), fdpe::core::InvalidArgument);
  bad = session(0, {0, 1});
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, bad), fdpe::core::InvalidArgument);
  bad = session(0, {1});
  bad.dim = 0;
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, bad), fdpe::core::InvalidArgument);
  bad = session(0, {1});
  bad.run_id = std::string(65, 'x');
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, bad), fdpe::core::InvalidArgument);
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, session(0, {}));  // an isolated agent
  EXPECT_EQ(ex.start({0, 0, 0}), ExchangeStatus::kOk);
  const std::vector<const double*>* out = nullptr;
  EXPECT_THROW(ex.publish({0, 0, 0}, {1, 2}), fdpe::core::InvalidArgument);
  ex.publish({0, 0, 0}, vec(1));
  EXPECT_EQ(ex.collect({0, 0, 0}, out), ExchangeStatus::kOk);
  EXPECT_TRUE(out->empty());
  EXPECT_EQ(ex.finish(), ExchangeStatus::kOk);
}

TEST(DdsWire, CdrRoundTripKeepsEveryBitOfEveryField) {
  // What the transport does to a message, without the network: serialize and deserialize with
  // the generated type support. Special doubles must come back bit for bit.
  fdpe::wire::CombineMessagePubSubType type;
  auto m = FakeNeighbour::message(3, "run-x", 0x123456789abcdefULL, {2, 7, 29});
  m.phi({-0.0, 4.9406564584124654e-324, 1e-310, std::numeric_limits<double>::max(), -1e300, 0.1});
  m.kind(fdpe::wire::HELLO);
  m.phase(fdpe::wire::FINISHED);
  m.fingerprint(0xfedcba9876543210ULL);
  m.target(5);
  m.cause(8);
  fdpe::wire::PeerRef r;
  r.agent(4);
  r.incarnation(77);
  r.phase(fdpe::wire::FAILED);
  m.heard().push_back(r);
  eprosima::fastrtps::rtps::SerializedPayload_t payload(type.getSerializedSizeProvider(&m)());
  ASSERT_TRUE(type.serialize(&m, &payload));
  fdpe::wire::CombineMessage back;
  ASSERT_TRUE(type.deserialize(&payload, &back));
  EXPECT_TRUE(same_bits(m.phi(), back.phi()));
  EXPECT_EQ(back.agent(), 3);
  EXPECT_EQ(back.run_id().to_string(), "run-x");
  EXPECT_EQ(back.round(), 7 * FakeNeighbour::kRoundsPerEpoch + 29);
  EXPECT_EQ(back.run(), 2u);
  EXPECT_EQ(back.epoch(), 7);
  EXPECT_EQ(back.iteration(), 29);
  EXPECT_EQ(back.incarnation(), 0x123456789abcdefULL);
  EXPECT_EQ(back.fingerprint(), 0xfedcba9876543210ULL);
  EXPECT_EQ(back.kind(), fdpe::wire::HELLO);
  EXPECT_EQ(back.phase(), fdpe::wire::FINISHED);
  EXPECT_EQ(back.target(), 5);
  EXPECT_EQ(back.cause(), 8);
  ASSERT_EQ(back.heard().size(), 1u);
  EXPECT_EQ(back.heard()[0].incarnation(), 77u);
  EXPECT_EQ(back.heard()[0].phase(), fdpe::wire::FAILED);
}

fdpe::core::RawDataset dataset(int agent, int n) {
  fdpe::core::RawDataset d;
  d.agent = agent;
  d.state_dim = 2;
  d.action_dim = 1;
  d.behaviour = {8.3 + agent, -5.8 - agent};
  for (int i = 0; i < n; ++i) {
    d.states.push_back(0.1 * i + agent);
    d.states.push_back(-0.2 * i);
    d.actions.push_back(std::sin(i + agent));
    d.rewards.push_back(-1.0 / (i + 1));
    d.next_states.push_back(0.1 * (i + 1) + agent);
    d.next_states.push_back(-0.2 * (i + 1));
  }
  return d;
}

void expect_same(const fdpe::core::RawDataset& a, const fdpe::core::RawDataset& b) {
  EXPECT_EQ(a.agent, b.agent);
  EXPECT_EQ(a.state_dim, b.state_dim);
  EXPECT_EQ(a.action_dim, b.action_dim);
  EXPECT_TRUE(same_bits(a.behaviour, b.behaviour));
  EXPECT_TRUE(same_bits(a.states, b.states));
  EXPECT_TRUE(same_bits(a.actions, b.actions));
  EXPECT_TRUE(same_bits(a.rewards, b.rewards));
  EXPECT_TRUE(same_bits(a.next_states, b.next_states));
}

TEST(DdsTrajectory, LateJoinerGetsItsOwnValidTrajectoryOnly) {
  auto cfg = test_config();
  fdpe::dds::Participant gen(cfg, "datagen");
  fdpe::dds::TrajectoryPublisher pub(gen, cfg);
  for (int k = 0; k < 3; ++k) pub.publish(dataset(k, 60), "run-t");
  pub.publish(dataset(7, 60), "other-run");
  const auto big = dataset(4, 50000);  // 2.4 MB: fragmented on the wire
  pub.publish(big, "run-t");
  auto bad = dataset(0, 60);
  bad.rewards[3] = std::nan("");
  EXPECT_THROW(pub.publish(bad, "run-t"), fdpe::core::InvalidArgument);

  // Subscribers created after the data was written: TRANSIENT_LOCAL delivers it.
  fdpe::dds::Participant agent1(cfg, "agent-1");
  fdpe::dds::TrajectorySubscriber mine(agent1, cfg, "run-t", 1);
  auto got = mine.wait_for(1, 30);
  ASSERT_TRUE(got.has_value());
  expect_same(dataset(1, 60), *got);
  // wait_for handed agent 1's over (moved out, not kept twice). The content filter kept the
  // others away: without it they would arrive and be rejected (other_agent, wrong_run_id).
  EXPECT_TRUE(mine.received().empty());
  EXPECT_EQ(mine.rejected(), 0u);
  EXPECT_THROW(mine.wait_for(2, 1), fdpe::core::InvalidArgument);

  fdpe::dds::TrajectorySubscriber all(agent1, cfg, "run-t");
  auto g4 = all.wait_for(4, 30);
  ASSERT_TRUE(g4.has_value());
  expect_same(big, *g4);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(all.wait_for(k, 30).has_value());
  EXPECT_FALSE(all.wait_for(7, 0.3).has_value());  // other run: never ours
  EXPECT_TRUE(pub.wait_for_readers(2, 10));
  EXPECT_TRUE(pub.wait_acknowledged(10));
}

// Agents that are up before the data generator writes: the writer knows their filters, filters
// on its side, and puts the filter information into every fragment (src/dds/qos.cpp,
// bound_trajectory_fragments). Without room for it a full fragment was never sent: "Buffer too
// small" for every try, and no agent got its trajectory.
TEST(DdsTrajectory, FragmentedTrajectoriesReachAgentsWhoseFiltersTheWriterKnows) {
  // As between processes: within one, Fast DDS hands samples over without RTPS messages, and
  // without writer-side filters. Restored at the end, for the tests after this one when the
  // binary runs them all in one process.
  using eprosima::fastrtps::xmlparser::XMLProfileManager;
  struct Restore {
    eprosima::fastrtps::LibrarySettingsAttributes before = XMLProfileManager::library_settings();
    ~Restore() { XMLProfileManager::library_settings(before); }
  } restore;
  eprosima::fastrtps::LibrarySettingsAttributes library = restore.before;
  library.intraprocess_delivery = eprosima::fastrtps::INTRAPROCESS_OFF;
  XMLProfileManager::library_settings(library);
  auto cfg = test_config();
  fdpe::dds::Participant a0(cfg, "agent-0"), a1(cfg, "agent-1");
  fdpe::dds::TrajectorySubscriber s0(a0, cfg, "run-f", 0), s1(a1, cfg, "run-f", 1);
  fdpe::dds::Participant gen(cfg, "datagen");
  fdpe::dds::TrajectoryPublisher pub(gen, cfg);
  ASSERT_TRUE(pub.wait_for_readers(2, 30));
  // The condition the data generator meets by chance: both filters registered at the writer.
  ASSERT_TRUE(fdpe::test::wait_until([&] { return gen.impl().agent_filter->live() == 2; }, 30))
      << "the writer registered " << gen.impl().agent_filter->live() << " of the agents' 2 filters";
  const auto d0 = dataset(0, 50000), d1 = dataset(1, 50000);  // 2.4 MB each: about 75 fragments
  pub.publish(d0, "run-f");
  pub.publish(d1, "run-f");
  auto g0 = s0.wait_for(0, 30);
  auto g1 = s1.wait_for(1, 30);
  ASSERT_TRUE(g0.has_value());
  ASSERT_TRUE(g1.has_value());
  expect_same(d0, *g0);
  expect_same(d1, *g1);
  EXPECT_TRUE(pub.wait_acknowledged(30));
}

// A participant-wide throughput controller would replace the trajectory writer's (Fast DDS 2.9
// registers both under the participant's name): above the bound, the publisher refuses.
TEST(DdsTrajectory, AParticipantThroughputControllerAboveTheFragmentBoundIsRefused) {
  std::ifstream in(FDPE_DDS_PROFILES);
  std::string xml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string anchor = "<participant profile_name=\"fdpe_participant\">\n      <rtps>";
  const auto at = xml.find(anchor);
  ASSERT_NE(at, std::string::npos);
  xml.insert(at + anchor.size(),
             "<throughputController><bytesPerPeriod>60000</bytesPerPeriod>"
             "<periodMillisecs>1</periodMillisecs></throughputController>");
  const auto path = std::filesystem::temp_directory_path() / ("fdpe-tc-" + std::to_string(getpid()) + ".xml");
  std::ofstream(path) << xml;
  auto cfg = test_config();
  cfg.profiles_file = path.string();
  fdpe::dds::Participant gen(cfg, "datagen");
  std::filesystem::remove(path);
  try {
    fdpe::dds::TrajectoryPublisher pub(gen, cfg);
    ADD_FAILURE() << "a 60000-byte participant throughput controller was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("throughputController (60000 bytes per 1 ms)"), std::string::npos) << e.what();
  }
}

// Fast DDS may log one error per retry in a loop; the bridge into FDPE's log keeps a repeated
// message to its first 10 lines and then every 10 000th, with the count so far.
TEST(DdsLog, ARepeatedFastDdsMessageIsLoggedTenTimesThenEveryTenThousandthWithItsCount) {
  const auto path = std::filesystem::temp_directory_path() / ("fdpe-bridge-" + std::to_string(getpid()) + ".log");
  fdpe::runtime::init_logging("fdpe-test", -1, "info", "json");
  fdpe::runtime::add_log_file(path.string());
  fdpe::dds::Participant p(test_config(), "log-bridge");  // installs the bridge
  for (int i = 0; i < 25000; ++i) EPROSIMA_LOG_ERROR(FDPE_TEST, "the same error every time");
  EPROSIMA_LOG_ERROR(FDPE_TEST, "another error");
  // Fast DDS's logging thread consumes the entries in order; Log::Flush may return before it has
  // (seen in CI), so the test waits for the last one to reach the file.
  std::vector<nlohmann::json> same, other;
  const bool all_there = fdpe::test::wait_until(
      [&] {
        same.clear();
        other.clear();
        std::ifstream f(path);
        for (std::string line; std::getline(f, line);) {
          const auto j = nlohmann::json::parse(line);
          if (j["event"] != "fastdds") continue;
          if (j["message"] == "the same error every time") same.push_back(j);
          if (j["message"] == "another error") other.push_back(j);
        }
        return !other.empty();
      },
      30);
  std::filesystem::remove(path);
  ASSERT_TRUE(all_there) << "the last Fast DDS entry never reached the log";
  ASSERT_EQ(same.size(), 12u);  // 1..10, 10 000, 20 000
  EXPECT_FALSE(same[0].contains("repeated"));
  EXPECT_EQ(same[1]["repeated"], 2);
  EXPECT_EQ(same[9]["repeated"], 10);
  EXPECT_TRUE(same[9].contains("note"));
  EXPECT_EQ(same[10]["repeated"], 10000);
  EXPECT_EQ(same[10]["not_logged_since_last"], 9989);
  EXPECT_EQ(same[11]["repeated"], 20000);
  EXPECT_EQ(same[11]["not_logged_since_last"], 9999);
  EXPECT_EQ(same[11]["level"], "error");
  EXPECT_EQ(same[11]["category"], "FDPE_TEST");
  ASSERT_EQ(other.size(), 1u);  // counted on its own
}

// The repeats admitted per message: the first 10 of each minute, and every 10 000th of all.
// ---- the exchange's doorbell -------------------------------------------------------------------

TEST(DdsDoorbell, RingsBeforeTheWaitAreKeptAndOneWaitConsumesThemAll) {
  fdpe::dds::detail::Doorbell bell;
  const auto past = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  EXPECT_FALSE(bell.wait_until(past));  // nothing rang: the deadline
  bell.ring();
  bell.ring();
  bell.ring();
  EXPECT_TRUE(bell.wait_until(past));   // kept, though the deadline has passed
  EXPECT_FALSE(bell.wait_until(past));  // all three consumed by that one return
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(bell.wait_until(t0 + std::chrono::milliseconds(20)));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(20));  // waited for it
}

TEST(DdsDoorbell, ARingFromAnotherThreadWakesAWaiterBlockedWithoutADeadline) {
  fdpe::dds::detail::Doorbell bell;
  std::atomic<pid_t> tid{0};
  std::atomic<bool> woke{false};
  std::thread waiter([&] {
    tid = static_cast<pid_t>(::syscall(SYS_gettid));
    woke = bell.wait_until(std::chrono::steady_clock::time_point::max());
  });
  // Ring only once the waiter sleeps in the kernel (its /proc state is S): a ring that could
  // only be kept would not show the wake-up.
  const auto sleeping = [&] {
    if (tid == 0) return false;
    std::ifstream st("/proc/self/task/" + std::to_string(tid.load()) + "/stat");
    std::string line;
    std::getline(st, line);
    const auto close = line.rfind(')');
    return close != std::string::npos && close + 2 < line.size() && line[close + 2] == 'S';
  };
  ASSERT_TRUE(fdpe::test::wait_until(sleeping, 10)) << "the waiter never blocked";
  EXPECT_FALSE(woke);
  bell.ring();
  waiter.join();
  EXPECT_TRUE(woke);
}

TEST(DdsLog, RepeatFilterAdmitsTheFirstTenOfEachMinuteAndEveryTenThousandth) {
  using fdpe::dds::detail::RepeatFilter;
  RepeatFilter r;
  const auto t0 = fdpe::dds::detail::Clock::now();
  int written = 0;
  for (int i = 0; i < 25000; ++i) written += r.admit("m", t0 + std::chrono::milliseconds(i)).write ? 1 : 0;
  EXPECT_EQ(written, 12);  // 25 s: one window
  const auto later = r.admit("m", t0 + std::chrono::seconds(86));  // a new window: written again
  EXPECT_TRUE(later.write);
  EXPECT_EQ(later.total, 25001u);
  EXPECT_EQ(later.in_window, 1u);
  EXPECT_EQ(later.skipped, 5000u);  // 20 001 .. 25 000
  EXPECT_TRUE(r.admit("another", t0).write);
  for (int i = 2; i <= 10; ++i) EXPECT_TRUE(r.admit("m", t0 + std::chrono::seconds(87)).write);
  EXPECT_FALSE(r.admit("m", t0 + std::chrono::seconds(87)).write);
}

TEST(DdsTrajectory, MalformedSamplesAreRejectedWithoutCrashing) {
  auto cfg = test_config();
  fdpe::dds::Participant gen(cfg, "raw-datagen");
  auto& gi = gen.impl();
  auto* rawpub = gi.participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  auto* raw = rawpub->create_datawriter(gi.topic(Endpoint::kTrajectory),
                                        fdpe::dds::detail::builtin_writer_qos(Endpoint::kTrajectory));
  ASSERT_NE(raw, nullptr);
  auto write = [&](const fdpe::core::RawDataset& d) {
    fdpe::wire::Trajectory w;
    w.agent(d.agent);
    w.run_id("run-m");
    w.state_dim(d.state_dim);
    w.action_dim(d.action_dim);
    w.behaviour(d.behaviour);
    w.states(d.states);
    w.actions(d.actions);
    w.rewards(d.rewards);
    w.next_states(d.next_states);
    ASSERT_TRUE(raw->write(&w));
  };
  fdpe::dds::Participant agent(cfg, "agent-3");
  fdpe::dds::TrajectorySubscriber sub(agent, cfg, "run-m", 3);
  auto nan = dataset(3, 10);
  nan.rewards[2] = std::nan("");
  write(nan);
  EXPECT_FALSE(sub.wait_for(3, 1.0).has_value());
  auto wrong = dataset(3, 10);
  wrong.states.pop_back();
  write(wrong);
  EXPECT_FALSE(sub.wait_for(3, 1.0).has_value());
  EXPECT_EQ(sub.rejected(), 2u);
  write(dataset(3, 10));
  auto got = sub.wait_for(3, 20);
  ASSERT_TRUE(got.has_value());
  expect_same(dataset(3, 10), *got);
}

TEST(DdsStatus, LatestPerAgentAndWaitUntil) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "agents");
  std::vector<std::unique_ptr<fdpe::dds::StatusPublisher>> pubs;
  for (int k = 0; k < 3; ++k) pubs.push_back(std::make_unique<fdpe::dds::StatusPublisher>(pa, cfg, k));
  fdpe::dds::Participant mon(cfg, "monitor");
  fdpe::dds::StatusSubscriber sub(mon, cfg, "run-s");
  for (int k = 0; k < 3; ++k) {
    fdpe::dds::AgentStatus s;
    s.agent = k;
    s.run_id = "run-s";
    s.incarnation = 0x100000000ULL + static_cast<std::uint64_t>(k);
    s.state = "running";
    pubs[static_cast<std::size_t>(k)]->publish(s);
    s.state = "done";
    s.epoch = 2000;
    s.theta = {-7.0953 - k, -1.36152, -4.45261};
    s.sq_error = 1e-14;
    s.sq_emp_error = std::nan("");
    pubs[static_cast<std::size_t>(k)]->publish(s);
  }
  fdpe::dds::AgentStatus other;
  other.agent = 9;
  other.run_id = "run-other";
  other.state = "done";
  fdpe::dds::StatusPublisher pub9(pa, cfg, 9);
  pub9.publish(other);
  const bool ok = sub.wait_until(
      [](const fdpe::dds::StatusSubscriber::StatusMap& m) {
        int done = 0;
        for (const auto& [k, s] : m) done += s.state == "done";
        return done == 3;
      },
      30, {}, "agents_done");
  ASSERT_TRUE(ok);
  const auto& m = sub.latest();
  EXPECT_EQ(m.size(), 3u);
  EXPECT_EQ(m.at(2).epoch, 2000);
  EXPECT_EQ(m.at(2).incarnation, 0x100000002ULL);
  EXPECT_TRUE(same_bits(m.at(2).theta, {-9.0953, -1.36152, -4.45261}));
  EXPECT_TRUE(std::isnan(m.at(1).sq_emp_error));
  EXPECT_GT(m.at(0).timestamp_ns, 0);
  fdpe::dds::AgentStatus bad;
  bad.state = std::string(33, 's');
  EXPECT_THROW(pubs[0]->publish(bad), fdpe::core::InvalidArgument);
  bad.state = "done";
  bad.agent = 1;  // agent 0's writer cannot speak for agent 1
  EXPECT_THROW(pubs[0]->publish(bad), fdpe::core::InvalidArgument);
  fdpe::core::StopSource stop;
  stop.request_stop();
  EXPECT_FALSE(sub.wait_until([](const auto&) { return false; }, 30, stop.token()));
}

// Without security too, a status counts only from a writer bound to the agent it claims (its
// partition agent.<k>): a writer in another agent's partition, or in a partition that names no
// agent, speaks for nobody (a writer in no partition never matches the agent.* readers).
// fdpe-datagen counts confirmations from these statuses (docs/security.md, threat model).
TEST(DdsStatus, AStatusFromAWriterNotBoundToItsAgentIsRejected) {
  auto cfg = test_config();
  fdpe::dds::Participant mon(cfg, "generator");
  fdpe::dds::StatusSubscriber sub(mon, cfg, "run-f");
  fdpe::dds::Participant forger(cfg, "forger");
  auto& fi = forger.impl();
  std::vector<fdds::Publisher*> pubs;
  std::vector<fdds::DataWriter*> writers;
  for (const std::string part : {"agent.2", "agent.x"}) {
    fdds::PublisherQos pq;
    pq.partition().push_back(part.c_str());
    pubs.push_back(fi.participant->create_publisher(pq));
    writers.push_back(pubs.back()->create_datawriter(fi.topic(Endpoint::kStatus),
                                                     fdpe::dds::detail::builtin_writer_qos(Endpoint::kStatus)));
    ASSERT_NE(writers.back(), nullptr);
  }
  fdpe::dds::StatusPublisher real(forger, cfg, 1);
  fdpe::dds::AgentStatus ok;
  ok.agent = 1;
  ok.run_id = "run-f";
  ok.state = "running";
  // Matched first (the reader's discovery of each writer), then written and acknowledged: the
  // forgeries are in the reader's queue before the real status is looked for.
  fdds::PublicationMatchedStatus st;
  ASSERT_TRUE(fdpe::test::wait_until([&] {
    for (auto* w : writers)
      if (w->get_publication_matched_status(st) != fdpe::dds::detail::ReturnCode_t::RETCODE_OK || st.current_count < 1) return false;
    return true;
  }, 30));
  fdpe::wire::AgentStatus forged;
  forged.agent(5);
  forged.run_id("run-f");
  forged.state("failed");
  for (auto* w : writers) {
    ASSERT_TRUE(w->write(&forged));
    ASSERT_EQ(w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(30, 0)), fdpe::dds::detail::ReturnCode_t::RETCODE_OK);
  }
  real.publish(ok);
  ASSERT_TRUE(sub.wait_until([](const auto& m) { return m.count(1) > 0; }, 30, {}, "agent_1"));
  EXPECT_EQ(sub.latest().count(5), 0u);
  EXPECT_EQ(sub.latest().size(), 1u);
  for (std::size_t i = 0; i < writers.size(); ++i) {
    pubs[i]->delete_datawriter(writers[i]);
    fi.participant->delete_publisher(pubs[i]);
  }
}

TEST(DdsReference, LatestAndLateJoiner) {
  auto cfg = test_config();
  fdpe::dds::Participant gen(cfg, "datagen");
  fdpe::dds::ReferencePublisher pub(gen, cfg);
  fdpe::dds::Reference r{"run-r", {-7.09530, -1.36152, -4.45261}, {-7.1, -1.3, -4.4}, {1e-3, -2e-3, 3e-3}};
  pub.publish(r);
  pub.publish({"run-x", {1}, {2}, {3}});
  fdpe::dds::Participant agent(cfg, "agent");
  fdpe::dds::ReferenceSubscriber sub(agent, cfg, "run-r");
  auto got = sub.wait_for(30);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->run_id, "run-r");
  EXPECT_TRUE(same_bits(r.theta_o, got->theta_o));
  EXPECT_TRUE(same_bits(r.theta_emp, got->theta_emp));
  EXPECT_TRUE(same_bits(r.omega_emp, got->omega_emp));
  ASSERT_TRUE(sub.latest().has_value());
  EXPECT_TRUE(same_bits(r.theta_o, sub.latest()->theta_o));
}

}  // namespace
