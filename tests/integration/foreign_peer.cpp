// fdpe-test-foreign: a participant that is not an FDPE agent, for the durability tests. It plays
// the roles that broke the swarm before agents were identified through a handshake:
//
//   --mode reader   subscribes to every agent's combine partition ("agent.*") and counts what it
//                   reads: a monitor, or any foreign reader, that matches before the swarm starts.
//                   Stopped with SIGSTOP it also becomes a reader that never acknowledges.
//   --mode flood    learns agent <as-agent>'s incarnation from its own messages, then writes
//                   --count forged CombineMessages with far-future tags in its partition
//                   "agent.<as-agent>", claiming to be that agent: what a hostile or broken
//                   writer could do to a neighbour's round buffer.
//
// Under DDS-Security (--security DIR --identity ID) it is a compromised or misconfigured
// participant with that identity's credentials:
//   --mode flood --incarnation N  writes without learning (its identity may not read there);
//                   --writer-agent W puts the writer in partition "agent.<W>" while the
//                   messages claim --as-agent (a forged sender id), --phi ok|nan|short picks
//                   what the vectors carry.
//   --mode status   writes one AgentStatus claiming --as-agent from a status writer in
//                   partition "agent.<W>".
// A writer the permissions refuse exits 4 with {"denied":...} on stdout.
//
// Prints {"ready":true} on stdout once its endpoint is created and, for the reader, matched;
// exits 0 on SIGTERM/SIGINT (reader) or after the flood.
#include <CLI/CLI.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>

#include <fastdds/dds/log/Log.hpp>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <memory>
#include <cstdio>
#include <mutex>
#include <algorithm>

#include "detail.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/signals.hpp"
#include "fdpePubSubTypes.h"
#include "../support/process.hpp"  // fdpe::test::scaled: the waits below scale like the tests' own

namespace fdds = eprosima::fastdds::dds;
using fdpe::dds::detail::Endpoint;

namespace {

class CountingListener : public fdds::DataReaderListener {
 public:
  void on_data_available(fdds::DataReader* r) override {
    fdpe::wire::CombineMessage m;
    fdds::SampleInfo info;
    while (r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK)
      if (!info.valid_data || m.incarnation() != ignored) ++taken;
  }
  std::uint64_t ignored = 0;  ///< samples with this incarnation are not counted (another tool's)
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) override {
    matched = s.current_count;
  }
  using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;
  std::atomic<long> taken{0};
  std::atomic<int> matched{0};
};

/// Counts the readers a writer matched, for the floods: under DDS-Security matching follows the
/// authentication handshake, and what is written before it reaches nobody.
class MatchListener : public fdds::DataWriterListener {
 public:
  void on_publication_matched(fdds::DataWriter*, const fdds::PublicationMatchedStatus& s) override {
    std::lock_guard<std::mutex> lk(mu);
    matched = s.current_count;
    cv.notify_all();
  }
  /// Whether at least one reader matched within timeout_s.
  bool wait(double timeout_s) {
    std::unique_lock<std::mutex> lk(mu);
    return cv.wait_for(lk, std::chrono::duration<double>(timeout_s), [&] { return matched > 0; });
  }
  std::mutex mu;
  std::condition_variable cv;
  int matched = 0;
};

/// A writer of `e` in `partition` with the agents' own QoS (profile and config), so that their
/// readers match, and a MatchListener. `writer` is null when Fast DDS refused it (under
/// DDS-Security: the permissions).
struct PartitionWriter {
  PartitionWriter(fdpe::dds::Participant::Impl& p, Endpoint e, const std::string& partition) : pi(p) {
    fdds::PublisherQos pq;
    pq.partition().push_back(partition.c_str());
    pub = pi.participant->create_publisher(pq);
    writer = pub->create_datawriter(pi.topic(e), pi.writer_qos(pub, e), &matched, fdds::StatusMask::publication_matched());
  }
  ~PartitionWriter() {
    if (writer != nullptr) pub->delete_datawriter(writer);
    pi.participant->delete_publisher(pub);
  }
  fdpe::dds::Participant::Impl& pi;
  MatchListener matched;
  fdds::Publisher* pub = nullptr;
  fdds::DataWriter* writer = nullptr;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fdpe-test-foreign: a non-agent participant for the durability tests"};
  fdpe::config::DdsConfig cfg;
  std::string mode = "reader", run_id;
  int as_agent = 0, count = 100000, from_epoch = 1000, to_epoch = 1999, writer_agent = -1;
  std::string identity, phi = "ok", read_partition = "agent.*";
  std::uint64_t given_incarnation = 0;
  app.add_option("--domain", cfg.domain)->required();
  app.add_option("--profiles", cfg.profiles_file);
  app.add_option("--mode", mode)->check(CLI::IsMember({"reader", "flood", "status"}));
  app.add_option("--security", cfg.security_dir, "a folder of fdpe-swarm certs (DDS-Security on)");
  app.add_option("--identity", identity, "the identity whose credentials it uses (agent-3, monitor, ...)");
  std::uint64_t ignore_incarnation = 0;
  app.add_option("--ignore-incarnation", ignore_incarnation, "reader: do not count samples with this incarnation");
  app.add_option("--read-partition", read_partition, "reader: the partition it subscribes to (default agent.*)");
  app.add_option("--incarnation", given_incarnation, "flood: forge this incarnation instead of learning it");
  app.add_option("--writer-agent", writer_agent, "the writer's partition agent.<W> (default: --as-agent)");
  app.add_option("--phi", phi, "flood: ok (6 finite values), nan, short (3 values)")->check(CLI::IsMember({"ok", "nan", "short"}));
  app.add_option("--run-id", run_id)->required();
  app.add_option("--as-agent", as_agent);
  app.add_option("--liveliness-lease", cfg.liveliness_lease_s, "the swarm's dds.liveliness_lease_s (QoS must match)");
  app.add_option("--count", count);
  app.add_option("--from-epoch", from_epoch, "forged tags cycle through epochs [from, to] of run 0");
  app.add_option("--to-epoch", to_epoch);
  CLI11_PARSE(app, argc, argv);
  if (!cfg.security_dir.empty()) cfg.security = fdpe::config::DdsConfig::Security::kOn;
  fdpe::runtime::init_logging("fdpe-test-foreign", -1, "warn");
  // Signals first, before Fast DDS starts threads (they must inherit the blocked mask).
  fdpe::core::StopSource stop;
  std::mutex mu;
  std::condition_variable cv;
  fdpe::runtime::StopSignals signals([&](int) {
    stop.request_stop();
    std::lock_guard<std::mutex> lk(mu);
    cv.notify_all();
  });

  if (writer_agent < 0) writer_agent = as_agent;
  const std::string writer_partition = "agent." + std::to_string(writer_agent);
  std::unique_ptr<fdpe::dds::Participant> owned;
  try {
    owned = std::make_unique<fdpe::dds::Participant>(cfg, "fdpe-test-foreign", -1, identity);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fdpe-test-foreign: %s\n", e.what());
    return 2;
  }
  auto& pi = owned->impl();
  auto denied = [&](const char* what) {
    fdds::Log::Flush();
    std::printf("{\"denied\":\"%s\",\"partition\":\"%s\"}\n", what, writer_partition.c_str());
    std::fflush(stdout);
    return 4;
  };
  if (mode == "status") {
    PartitionWriter w(pi, Endpoint::kStatus, writer_partition);
    if (w.writer == nullptr) return denied("status writer");
    std::printf("{\"ready\":true,\"matched\":%s}\n", w.matched.wait(fdpe::test::scaled(120)) ? "true" : "false");
    std::fflush(stdout);
    fdpe::wire::AgentStatus st;
    st.agent(as_agent);
    st.run_id(run_id);
    st.state("failed");  // a forged "failed": the generator would stop waiting for that agent
    st.epoch(1);
    w.writer->write(&st);
    // Until a reader has it (or the stop): the test ends it once the swarm finished.
    std::unique_lock<std::mutex> lk(mu);
    cv.wait(lk, [&] { return stop.stop_requested(); });
    return 0;
  }
  if (mode == "reader") {
    fdds::SubscriberQos sq;
    sq.partition().push_back(read_partition.c_str());
    auto* sub = pi.participant->create_subscriber(sq);
    CountingListener listener;
    listener.ignored = ignore_incarnation;
    auto* reader = sub->create_datareader(pi.topic(Endpoint::kCombine), pi.reader_qos(sub, Endpoint::kCombine), &listener);
    if (reader == nullptr) return owned->secure() ? denied("combine reader") : 1;
    std::printf("{\"ready\":true}\n");
    std::fflush(stdout);
    std::unique_lock<std::mutex> lk(mu);
    cv.wait(lk, [&] { return stop.stop_requested(); });
    std::printf("{\"taken\":%ld,\"matched\":%d}\n", listener.taken.load(), listener.matched.load());
    reader->set_listener(nullptr);
    sub->delete_datareader(reader);
    pi.participant->delete_subscriber(sub);
    return 0;
  }

  // Learn the impersonated agent's incarnation from one of its messages.
  std::uint64_t incarnation = given_incarnation;
  if (incarnation == 0) {
    fdds::SubscriberQos sq;
    sq.partition().push_back(("agent." + std::to_string(as_agent)).c_str());
    auto* sub = pi.participant->create_subscriber(sq);
    auto* reader = sub->create_datareader(pi.topic(Endpoint::kCombine), pi.reader_qos(sub, Endpoint::kCombine));
    if (reader == nullptr) return 1;
    fdpe::wire::CombineMessage in;
    fdds::SampleInfo info;
    const fdpe::dds::detail::Duration_t slice(1, 0);
    for (int tries = 0; tries < fdpe::test::scaled(120) && incarnation == 0; ++tries) {
      if (!reader->wait_for_unread_message(slice)) continue;
      while (reader->take_next_sample(&in, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
        if (info.valid_data && in.agent() == as_agent) incarnation = in.incarnation();
    }
    sub->delete_datareader(reader);
    pi.participant->delete_subscriber(sub);
    if (incarnation == 0) {
      std::fprintf(stderr, "fdpe-test-foreign: heard nothing from agent %d\n", as_agent);
      return 3;
    }
  }
  // KEEP_LAST (the agents' combine QoS): the flood never waits for anyone.
  PartitionWriter w(pi, Endpoint::kCombine, writer_partition);
  if (w.writer == nullptr) return owned->secure() ? denied("combine writer") : 1;
  // With credentials, wait until a neighbour matched (the flood targets it); without, nobody ever
  // will under security, and the flood is written blind.
  const bool any = owned->secure() ? w.matched.wait(fdpe::test::scaled(120)) : true;
  std::printf("{\"ready\":true,\"matched\":%s}\n", any ? "true" : "false");
  std::fflush(stdout);
  fdpe::wire::CombineMessage m;
  m.agent(as_agent);
  m.run_id(run_id);
  m.kind(fdpe::wire::VECTOR);
  m.incarnation(incarnation);  // the real agent's: the forgeries pass the identity checks
  m.target(-1);
  m.cause(-1);
  if (phi == "nan")
    m.phi({1, 2, std::nan(""), 4, 5, 6});
  else if (phi == "short")
    m.phi({1, 2, 3});
  else
    m.phi({1, 2, 3, 4, 5, 6});
  for (int i = 0; i < count; ++i) {
    m.run(0);
    m.epoch(from_epoch + (i / 30) % std::max(1, to_epoch - from_epoch + 1));  // far in the future
    m.iteration(i % 30);
    m.round(m.epoch() * 30 + m.iteration());  // what receivers number by (J = 30 in the tests' swarms)
    w.writer->write(&m);
  }
  // Delivered before the writer goes (a deleted writer's unsent samples are lost); the receivers
  // acknowledge what they rejected too.
  w.writer->wait_for_acknowledgments(
      fdpe::dds::detail::Duration_t(std::max<std::int32_t>(1, static_cast<std::int32_t>(fdpe::test::scaled(30))), 0));
  std::printf("{\"written\":%d}\n", count);
  return 0;
}
