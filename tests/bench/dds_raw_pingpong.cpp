// The raw Fast DDS half of fdpe-dds-pingpong: a bare DomainParticipant, DataWriter and
// DataReader per side, the CombineMessage wire type, and the combine writer/reader QoS of the XML
// profiles, so that the only difference from the exchange path is the exchange itself. Each side's
// own thread blocks in a WaitSet on the reader's DATA_AVAILABLE status condition, takes the
// sample and (pong) writes it back, which is how an application thread that does the maths would
// use DDS without FDPE's exchange.
#include "dds_raw_pingpong.hpp"

#include <algorithm>
#include <fastdds/dds/core/condition/StatusCondition.hpp>
#include <fastdds/dds/core/condition/WaitSet.hpp>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/common/Time_t.h>

#include <chrono>
#include <mutex>
#include <stdexcept>
#include <string>

#include "fdpePubSubTypes.h"

namespace fdpe::bench {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;
using Clock = std::chrono::steady_clock;

namespace {

template <class T>
T* must(T* p, const std::string& what) {
  if (p == nullptr) throw std::runtime_error("raw ping-pong: cannot create " + what);
  return p;
}

eprosima::fastrtps::Duration_t to_dds(double s) {
  const auto sec = static_cast<std::int32_t>(s);
  return eprosima::fastrtps::Duration_t(sec, static_cast<std::uint32_t>((s - sec) * 1e9));
}

/// One side: writes on `out_topic`, reads `in_topic`.
class Side {
 public:
  Side(const RawOptions& o, const std::string& out_topic, const std::string& in_topic) : o_(o) {
    // --mode thread builds both sides in one process: load the profiles once at a time.
    static std::mutex load_mu;
    std::lock_guard<std::mutex> lk(load_mu);
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    if (factory->load_XML_profiles_file(o.profiles) != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error("raw ping-pong: cannot load XML profiles " + o.profiles);
    participant_ = must(factory->create_participant_with_profile(static_cast<fdds::DomainId_t>(o.domain),
                                                                 "fdpe_participant"),
                        "participant from profile fdpe_participant in " + o.profiles);
    type_.register_type(participant_);
    out_ = must(participant_->create_topic(out_topic, type_.get_type_name(), fdds::TOPIC_QOS_DEFAULT), out_topic);
    in_ = must(participant_->create_topic(in_topic, type_.get_type_name(), fdds::TOPIC_QOS_DEFAULT), in_topic);
    publisher_ = must(participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT), "publisher");
    subscriber_ = must(participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT), "subscriber");
    const std::string wp = o.best_effort ? "fdpe_vectors_writer" : "fdpe_combine_writer";
    const std::string rp = o.best_effort ? "fdpe_vectors_reader" : "fdpe_combine_reader";
    writer_ = must(publisher_->create_datawriter_with_profile(out_, wp), "DataWriter from profile " + wp);
    reader_ = must(subscriber_->create_datareader_with_profile(in_, rp), "DataReader from profile " + rp);
    reader_->get_statuscondition().set_enabled_statuses(fdds::StatusMask::data_available());
    waitset_.attach_condition(reader_->get_statuscondition());
  }

  ~Side() {
    waitset_.detach_condition(reader_->get_statuscondition());
    participant_->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  Side(const Side&) = delete;
  Side& operator=(const Side&) = delete;

  /// Until the writer and the reader each matched the other side.
  bool wait_matched() {
    const auto deadline = Clock::now() + std::chrono::duration<double>(o_.timeout_s);
    fdds::WaitSet ws;
    fdds::StatusCondition& wc = writer_->get_statuscondition();
    fdds::StatusCondition& rc = reader_->get_statuscondition();
    wc.set_enabled_statuses(fdds::StatusMask::publication_matched());
    rc.set_enabled_statuses(fdds::StatusMask::subscription_matched());
    waitset_.detach_condition(rc);
    ws.attach_condition(wc);
    ws.attach_condition(rc);
    bool ok = false;
    for (;;) {
      fdds::PublicationMatchedStatus pm;
      fdds::SubscriptionMatchedStatus sm;
      writer_->get_publication_matched_status(pm);
      reader_->get_subscription_matched_status(sm);
      if (pm.current_count >= 1 && sm.current_count >= 1) {
        ok = true;
        break;
      }
      const double left = std::chrono::duration<double>(deadline - Clock::now()).count();
      if (left <= 0) break;
      fdds::ConditionSeq active;
      ws.wait(active, to_dds(left));
    }
    ws.detach_condition(wc);
    ws.detach_condition(rc);
    rc.set_enabled_statuses(fdds::StatusMask::data_available());
    waitset_.attach_condition(rc);
    return ok;
  }

  void write(wire::CombineMessage& v) {
    if (!writer_->write(&v)) throw std::runtime_error("raw ping-pong: write failed");
  }

  /// Blocks until a sample is taken into `v`; false on timeout (`timeout_s`, default the options').
  bool take(wire::CombineMessage& v, double timeout_s = -1) {
    const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s < 0 ? o_.timeout_s : timeout_s);
    for (;;) {
      fdds::SampleInfo info;
      while (reader_->take_next_sample(&v, &info) == ReturnCode_t::RETCODE_OK)
        if (info.valid_data) return true;
      const double left = std::chrono::duration<double>(deadline - Clock::now()).count();
      if (left <= 0) return false;
      fdds::ConditionSeq active;
      ++waits_;
      waitset_.wait(active, to_dds(left));
    }
  }

  bool wait_acknowledged() { return writer_->wait_for_acknowledgments(to_dds(o_.timeout_s)) == ReturnCode_t::RETCODE_OK; }
  std::uint64_t waits() const { return waits_; }

 private:
  const RawOptions& o_;
  fdds::DomainParticipant* participant_ = nullptr;
  fdds::TypeSupport type_{new wire::CombineMessagePubSubType()};
  fdds::Topic* out_ = nullptr;
  fdds::Topic* in_ = nullptr;
  fdds::Publisher* publisher_ = nullptr;
  fdds::Subscriber* subscriber_ = nullptr;
  fdds::DataWriter* writer_ = nullptr;
  fdds::DataReader* reader_ = nullptr;
  fdds::WaitSet waitset_;
  std::uint64_t waits_ = 0;
};

const char* kPing = "fdpe_pingpong_ping";
const char* kPong = "fdpe_pingpong_pong";

}  // namespace

int raw_pong(const RawOptions& o) {
  Side side(o, kPong, kPing);
  if (!side.wait_matched()) return 3;
  wire::CombineMessage v;
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    if (!side.take(v)) return 3;
    v.agent(1);
    side.write(v);
  }
  return side.wait_acknowledged() ? 0 : 3;
}

std::vector<double> raw_ping(const RawOptions& o) {
  Side side(o, kPing, kPong);
  if (!side.wait_matched()) return {};
  wire::CombineMessage out, in;
  out.agent(0);
  out.run_id(o.run_id);
  out.phi().assign(static_cast<std::size_t>(o.dim), 0.0);
  std::vector<double> rtt;
  rtt.reserve(static_cast<std::size_t>(o.samples));
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    out.iteration(i);
    for (int j = 0; j < o.dim; ++j) out.phi()[static_cast<std::size_t>(j)] = i + 0.001 * j;
    const auto t0 = Clock::now();
    side.write(out);
    if (!side.take(in)) return {};
    const auto t1 = Clock::now();
    if (in.iteration() != i || in.phi() != out.phi()) return {};
    if (i >= o.warmup) rtt.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
  }
  side.wait_acknowledged();
  return rtt;
}

std::vector<double> raw_symmetric(const RawOptions& o, int me) {
  Side side(o, me == 0 ? kPing : kPong, me == 0 ? kPong : kPing);
  if (!side.wait_matched()) return {};
  wire::CombineMessage out, in;
  out.agent(me);
  out.run_id(o.run_id);
  out.phi().assign(static_cast<std::size_t>(o.dim), 0.0);
  std::vector<double> rounds;
  rounds.reserve(static_cast<std::size_t>(o.samples));
  auto last = Clock::now();
  // BEST_EFFORT: a sample may be lost (also the first ones, before the other side's reader has
  // matched). As the lockstep protocol does, the side that waits longer than kResendS writes its
  // round again; the other side's latest round >= i completes round i.
  constexpr double kResendS = 0.005;
  int latest = -1;
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    out.iteration(i);
    for (int j = 0; j < o.dim; ++j) out.phi()[static_cast<std::size_t>(j)] = i + 0.001 * j + me;
    side.write(out);
    if (o.best_effort) {
      const auto give_up = Clock::now() + std::chrono::duration<double>(o.timeout_s);
      while (latest < i) {
        if (side.take(in, kResendS)) {
          latest = std::max(latest, static_cast<int>(in.iteration()));
          continue;
        }
        if (Clock::now() >= give_up) return {};
        side.write(out);
      }
    } else {
      // KEEP_LAST history and reliable in-order delivery: the other side's round i is the next
      // sample, never an older one; a later one cannot come before it was given ours.
      if (!side.take(in) || in.iteration() != i) return {};
    }
    const auto now = Clock::now();
    if (i >= o.warmup) rounds.push_back(std::chrono::duration<double, std::micro>(now - last).count());
    last = now;
  }
  if (o.best_effort) {
    // The other side may still miss our last round: keep answering until it stops asking.
    while (side.take(in, 20 * kResendS)) side.write(out);
  } else if (!side.wait_acknowledged()) {
    return {};
  }
  return rounds;
}

}  // namespace fdpe::bench
