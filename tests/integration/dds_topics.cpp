// In-process tests of fdpe_dds over real Fast DDS participants (two per test, one domain per
// test process): the exchange's checks on incoming samples (rejections, stale, duplicates,
// early rounds, timeout, stop, peer loss), and the trajectory, status and reference topics
// including late joiners and malformed samples. Malformed samples are written with raw Fast DDS
// writers of the generated types, which is why this test links fdpe_idl.
#include <gtest/gtest.h>

#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <thread>
#include <unistd.h>

#include "detail.hpp"  // src/dds: internal QoS catalogue and entities
#include "fdpe/core/errors.hpp"
#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/dds/trajectory.hpp"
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

/// A raw CombineVector writer in partition "agent.<as_agent>", plus a raw reader in
/// "agent.<listen_to>" so that the exchange under test sees its neighbour's reader.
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
  /// A VOLATILE writer drops what it writes before it has matched a reader: wait for that.
  bool wait_writer_matched(double timeout_s) {
    return fdpe::dds::detail::wait_logged(
        signals_, timeout_s, 0, nullptr, [&] { return signals_.writer_matched >= 1; }, [] {});
  }
  void send(int agent, const std::string& run_id, const IterationTag& t, const std::vector<double>& phi) {
    fdpe::wire::CombineVector s;
    s.agent(agent);
    s.run_id(run_id);
    s.run(t.run);
    s.epoch(t.epoch);
    s.iteration(t.iteration);
    s.phi(phi);
    ASSERT_TRUE(writer_->write(&s));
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

TEST(DdsExchangeChecks, RejectsStaleDuplicatesAndKeepsEarlyRounds) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "agent-under-test");
  fdpe::dds::Participant pb(cfg, "fake-neighbour");
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, "run-a", 0, {1}, 6);
  FakeNeighbour fake(pb, 1, 0);
  ASSERT_TRUE(fake.ok());
  ASSERT_TRUE(ex.wait_matched(20));
  ASSERT_TRUE(fake.wait_writer_matched(20));
  EXPECT_EQ(ex.writer_matched(), 1);
  EXPECT_EQ(ex.reader_matched(), 1);

  const IterationTag t0{0, 0, 0}, t1{0, 0, 1}, t2{0, 0, 2}, t3{0, 1, 0};
  fake.send(1, "run-a", t0, vec(1));
  fake.send(1, "run-b", t0, vec(100));                                   // wrong run_id
  fake.send(5, "run-a", t0, vec(200));                                   // not a neighbour
  fake.send(1, "run-a", t0, {1, 2, 3, 4, 5});                            // wrong length
  fake.send(1, "run-a", t0, {1, 2, std::nan(""), 4, 5, 6});              // non-finite
  fake.send(1, "run-a", t0, {1, 2, 3, 4, 5, std::numeric_limits<double>::infinity()});
  fake.send(1, "run-a", t0, vec(300));                                   // duplicate of t0
  fake.send(1, "run-a", t2, vec(2));                                     // early
  std::vector<const double*> out;
  ex.publish(t0, vec(-1));
  ASSERT_EQ(ex.collect(t0, out), ExchangeStatus::kOk);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(same_bits(vec(1), out[0]));  // the first valid one, not the duplicate

  fake.send(1, "run-a", t1, vec(3));
  ASSERT_EQ(ex.collect(t1, out), ExchangeStatus::kOk);
  EXPECT_TRUE(same_bits(vec(3), out[0]));
  auto c = ex.counters();  // t1 was sent last: everything before it has been processed
  EXPECT_EQ(c.rejected, 5u);
  EXPECT_EQ(c.duplicates, 1u);
  EXPECT_EQ(c.accepted, 3u);

  fake.send(1, "run-a", t0, vec(4));  // stale
  fake.send(1, "run-a", t3, vec(5));
  ASSERT_EQ(ex.collect(t2, out), ExchangeStatus::kOk);  // kept from earlier
  EXPECT_TRUE(same_bits(vec(2), out[0]));
  ASSERT_EQ(ex.collect(t3, out), ExchangeStatus::kOk);
  EXPECT_TRUE(same_bits(vec(5), out[0]));
  c = ex.counters();
  EXPECT_EQ(c.stale, 1u);
  EXPECT_EQ(c.published, 1u);

  // Nobody sends round t3+1: timeout.
  auto short_cfg = cfg;
  short_cfg.iteration_timeout_s = 0.5;
  short_cfg.start_timeout_s = 0;  // no start window: the iteration timeout applies at once
  fdpe::dds::DdsNeighbourExchange ex2(pa, short_cfg, "run-a", 2, {1}, 6);
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(ex2.collect({0, 7, 0}, out), ExchangeStatus::kTimeout);
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(450));

  // The neighbour's writer goes away: peer lost, not a 20 s timeout.
  fake.drop_writer();
  EXPECT_EQ(ex.collect({0, 2, 0}, out), ExchangeStatus::kPeerLost);
}

TEST(DdsExchangeChecks, StopWakesCollect) {
  auto cfg = test_config();
  cfg.iteration_timeout_s = 60;
  fdpe::dds::Participant pa(cfg, "agent-under-test");
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, "run-a", 0, {1}, 6);
  std::vector<const double*> out;
  const auto start = std::chrono::steady_clock::now();
  std::thread stopper([&] { ex.stop(); });
  const auto st = ex.collect({0, 0, 0}, out);
  stopper.join();
  EXPECT_EQ(st, ExchangeStatus::kStopped);
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(10));
  EXPECT_FALSE(ex.wait_matched(60));
  EXPECT_FALSE(ex.wait_acknowledged(60));
}

TEST(DdsExchangeChecks, WhileStartingARoundMayWaitUntilTheStartDeadline) {
  auto cfg = test_config();
  cfg.start_timeout_s = 1.5;      // neighbours may still be in their start barrier until then
  cfg.iteration_timeout_s = 0.2;  // afterwards a round gets this long
  fdpe::dds::Participant pa(cfg, "starting");
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, "run-a", 0, {1}, 6);
  std::vector<const double*> out;
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(ex.collect({0, 0, 0}, out), ExchangeStatus::kTimeout);
  const auto t1 = std::chrono::steady_clock::now();
  EXPECT_GE(t1 - t0, std::chrono::milliseconds(1300));  // the start window, not 0.2 s
  EXPECT_EQ(ex.collect({0, 0, 1}, out), ExchangeStatus::kTimeout);
  const auto t2 = std::chrono::steady_clock::now();
  EXPECT_GE(t2 - t1, std::chrono::milliseconds(190));
  EXPECT_LT(t2 - t1, std::chrono::milliseconds(1000));  // the window has passed
}

TEST(DdsExchangeChecks, ValidatesArguments) {
  auto cfg = test_config();
  fdpe::dds::Participant pa(cfg, "args");
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, "r", 0, {2, 1}, 6), fdpe::core::InvalidArgument);
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, "r", 0, {0, 1}, 6), fdpe::core::InvalidArgument);
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, "r", 0, {1}, 0), fdpe::core::InvalidArgument);
  EXPECT_THROW(fdpe::dds::DdsNeighbourExchange(pa, cfg, std::string(65, 'x'), 0, {1}, 6),
               fdpe::core::InvalidArgument);
  fdpe::dds::DdsNeighbourExchange ex(pa, cfg, "r", 0, {}, 6);  // isolated agent
  EXPECT_TRUE(ex.wait_matched(1));
  std::vector<const double*> out;
  EXPECT_EQ(ex.collect({0, 0, 0}, out), ExchangeStatus::kOk);
  EXPECT_TRUE(out.empty());
  EXPECT_THROW(ex.publish({0, 0, 0}, {1, 2}), fdpe::core::InvalidArgument);
  EXPECT_THROW(ex.publish({0, 0, 0}, {1, 2, 3, 4, 5, std::nan("")}), fdpe::core::InvalidArgument);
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
  EXPECT_EQ(mine.received().size(), 1u);  // the content filter kept the others away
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
  fdpe::dds::StatusPublisher pub(pa, cfg);
  fdpe::dds::Participant mon(cfg, "monitor");
  fdpe::dds::StatusSubscriber sub(mon, cfg, "run-s");
  for (int k = 0; k < 3; ++k) {
    fdpe::dds::AgentStatus s;
    s.agent = k;
    s.run_id = "run-s";
    s.state = "running";
    pub.publish(s);
    s.state = "done";
    s.epoch = 2000;
    s.theta = {-7.0953 - k, -1.36152, -4.45261};
    s.sq_error = 1e-14;
    s.sq_emp_error = std::nan("");
    pub.publish(s);
  }
  fdpe::dds::AgentStatus other;
  other.agent = 9;
  other.run_id = "run-other";
  other.state = "done";
  pub.publish(other);
  const bool ok = sub.wait_until(
      [](const fdpe::dds::StatusSubscriber::StatusMap& m) {
        int done = 0;
        for (const auto& [k, s] : m) done += s.state == "done";
        return done == 3;
      },
      30, nullptr, "agents_done");
  ASSERT_TRUE(ok);
  const auto& m = sub.latest();
  EXPECT_EQ(m.size(), 3u);
  EXPECT_EQ(m.at(2).epoch, 2000);
  EXPECT_TRUE(same_bits(m.at(2).theta, {-9.0953, -1.36152, -4.45261}));
  EXPECT_TRUE(std::isnan(m.at(1).sq_emp_error));
  EXPECT_GT(m.at(0).timestamp_ns, 0);
  fdpe::dds::AgentStatus bad;
  bad.state = std::string(33, 's');
  EXPECT_THROW(pub.publish(bad), fdpe::core::InvalidArgument);
  std::atomic<bool> stop{true};
  EXPECT_FALSE(sub.wait_until([](const auto&) { return false; }, 30, &stop));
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
