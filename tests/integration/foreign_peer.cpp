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
// Prints {"ready":true} on stdout once its endpoint is created and, for the reader, matched;
// exits 0 on SIGTERM/SIGINT (reader) or after the flood.
#include <CLI/CLI.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <algorithm>

#include "detail.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/signals.hpp"
#include "fdpePubSubTypes.h"

namespace fdds = eprosima::fastdds::dds;
using fdpe::dds::detail::Endpoint;

namespace {

class CountingListener : public fdds::DataReaderListener {
 public:
  void on_data_available(fdds::DataReader* r) override {
    fdpe::wire::CombineMessage m;
    fdds::SampleInfo info;
    while (r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) ++taken;
  }
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) override {
    matched = s.current_count;
  }
  using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;
  std::atomic<long> taken{0};
  std::atomic<int> matched{0};
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fdpe-test-foreign: a non-agent participant for the durability tests"};
  fdpe::config::DdsConfig cfg;
  std::string mode = "reader", run_id;
  int as_agent = 0, count = 100000, from_epoch = 1000, to_epoch = 1999;
  app.add_option("--domain", cfg.domain)->required();
  app.add_option("--profiles", cfg.profiles_file);
  app.add_option("--mode", mode)->check(CLI::IsMember({"reader", "flood"}));
  app.add_option("--run-id", run_id)->required();
  app.add_option("--as-agent", as_agent);
  app.add_option("--liveliness-lease", cfg.liveliness_lease_s, "the swarm's dds.liveliness_lease_s (QoS must match)");
  app.add_option("--count", count);
  app.add_option("--from-epoch", from_epoch, "forged tags cycle through epochs [from, to] of run 0");
  app.add_option("--to-epoch", to_epoch);
  CLI11_PARSE(app, argc, argv);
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

  fdpe::dds::Participant p(cfg, "fdpe-test-foreign");
  auto& pi = p.impl();
  if (mode == "reader") {
    fdds::SubscriberQos sq;
    sq.partition().push_back("agent.*");
    auto* sub = pi.participant->create_subscriber(sq);
    CountingListener listener;
    auto* reader = sub->create_datareader(pi.topic(Endpoint::kCombine), pi.reader_qos(sub, Endpoint::kCombine), &listener);
    if (reader == nullptr) return 1;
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
  std::uint64_t incarnation = 0;
  {
    fdds::SubscriberQos sq;
    sq.partition().push_back(("agent." + std::to_string(as_agent)).c_str());
    auto* sub = pi.participant->create_subscriber(sq);
    auto* reader = sub->create_datareader(pi.topic(Endpoint::kCombine), pi.reader_qos(sub, Endpoint::kCombine));
    if (reader == nullptr) return 1;
    fdpe::wire::CombineMessage in;
    fdds::SampleInfo info;
    const fdpe::dds::detail::Duration_t slice(1, 0);
    for (int tries = 0; tries < 120 && incarnation == 0; ++tries) {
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
  fdds::PublisherQos pq;
  pq.partition().push_back(("agent." + std::to_string(as_agent)).c_str());
  auto* pub = pi.participant->create_publisher(pq);
  // The agents' own writer QoS (profile and config), so that their readers match; KEEP_LAST:
  // the flood never waits for anyone.
  auto* writer = pub->create_datawriter(pi.topic(Endpoint::kCombine), pi.writer_qos(pub, Endpoint::kCombine));
  if (writer == nullptr) return 1;
  std::printf("{\"ready\":true}\n");
  std::fflush(stdout);
  fdpe::wire::CombineMessage m;
  m.agent(as_agent);
  m.run_id(run_id);
  m.kind(fdpe::wire::VECTOR);
  m.incarnation(incarnation);  // the real agent's: the forgeries pass the identity checks
  m.target(-1);
  m.cause(-1);
  m.phi({1, 2, 3, 4, 5, 6});
  for (int i = 0; i < count; ++i) {
    m.run(0);
    m.epoch(from_epoch + (i / 30) % std::max(1, to_epoch - from_epoch + 1));  // far in the future
    m.iteration(i % 30);
    writer->write(&m);
  }
  std::printf("{\"written\":%d}\n", count);
  pub->delete_datawriter(writer);
  pi.participant->delete_publisher(pub);
  return 0;
}
