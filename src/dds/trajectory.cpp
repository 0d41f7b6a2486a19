#include "fdpe/dds/trajectory.hpp"

#include <fastdds/dds/topic/ContentFilteredTopic.hpp>

#include <atomic>
#include <cstring>
#include <stdexcept>

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpePubSubTypes.h"
#include "wire.hpp"

namespace fdpe::dds {

namespace fdds = eprosima::fastdds::dds;
using detail::Clock;
using detail::Endpoint;
using detail::ReturnCode_t;
using Wire = fdpe::wire::Trajectory;

namespace {

void check_wire_bounds(const core::RawDataset& d) {
  detail::check_bounded("behaviour", d.behaviour.size(), detail::kMaxBehaviour);
  detail::check_bounded("states", d.states.size(), detail::kMaxTrajectory);
  detail::check_bounded("actions", d.actions.size(), detail::kMaxTrajectory);
  detail::check_bounded("rewards", d.rewards.size(), detail::kMaxTrajectory);
  detail::check_bounded("next_states", d.next_states.size(), detail::kMaxTrajectory);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Content filter "agent == <param 0>" on the serialized Trajectory: its first member is the
// 4-byte key `agent`, right after the 4-byte CDR encapsulation header, so the filter reads 4
// bytes and needs no TypeObject (which the DDS-SQL filter would).
namespace detail {

// Fast DDS creates and updates the filter on its discovery thread (create_content_filter when a
// filtered reader is matched) and calls evaluate() on the writing thread: agent_ is atomic, with
// release/acquire, so that evaluate() sees a fully constructed filter however Fast DDS hands the
// pointer over (TSan reported the constructor's write against evaluate()'s read).
class AgentFilter final : public fdds::IContentFilter {
 public:
  explicit AgentFilter(std::int32_t agent) { agent_.store(agent, std::memory_order_release); }
  void set(std::int32_t agent) { agent_.store(agent, std::memory_order_release); }
  bool evaluate(const SerializedPayload& payload, const FilterSampleInfo&, const GUID_t&) const override {
    if (payload.data == nullptr || payload.length < 8) return false;
    const bool little = (payload.data[1] & 0x01) != 0;  // CDR_LE = 0x0001, CDR_BE = 0x0000
    const unsigned char* b = payload.data + 4;
    const std::uint32_t u = little ? (std::uint32_t(b[0]) | std::uint32_t(b[1]) << 8 | std::uint32_t(b[2]) << 16 |
                                      std::uint32_t(b[3]) << 24)
                                   : (std::uint32_t(b[3]) | std::uint32_t(b[2]) << 8 | std::uint32_t(b[1]) << 16 |
                                      std::uint32_t(b[0]) << 24);
    std::int32_t v;
    std::memcpy(&v, &u, sizeof v);
    return v == agent_.load(std::memory_order_acquire);
  }

 private:
  std::atomic<std::int32_t> agent_{0};
};

ReturnCode_t AgentFilterFactory::create_content_filter(const char*, const char*, const fdds::TopicDataType*,
                                                       const char*, const ParameterSeq& params,
                                                       fdds::IContentFilter*& instance) {
  if (params.length() != 1 || params[0] == nullptr) return ReturnCode_t::RETCODE_BAD_PARAMETER;
  char* end = nullptr;
  const long v = std::strtol(params[0], &end, 10);
  if (end == params[0] || *end != '\0') return ReturnCode_t::RETCODE_BAD_PARAMETER;
  if (instance != nullptr) {
    static_cast<AgentFilter*>(instance)->set(static_cast<std::int32_t>(v));
  } else {
    instance = new AgentFilter(static_cast<std::int32_t>(v));
  }
  return ReturnCode_t::RETCODE_OK;
}

ReturnCode_t AgentFilterFactory::delete_content_filter(const char*, fdds::IContentFilter* instance) {
  delete static_cast<AgentFilter*>(instance);
  return ReturnCode_t::RETCODE_OK;
}


}  // namespace detail

// ---------------------------------------------------------------------------------------------

struct TrajectoryPublisher::Impl {
  Participant::Impl& p;
  config::DdsConfig cfg;
  detail::Signals sig;
  detail::WriterListener listener{sig};
  fdds::Publisher* publisher = nullptr;
  fdds::DataWriter* writer = nullptr;
  Wire out;

  Impl(Participant::Impl& pi, const config::DdsConfig& c) : p(pi), cfg(c) {}
  ~Impl() {
    if (writer != nullptr) {
      writer->set_listener(nullptr);
      publisher->delete_datawriter(writer);
    }
    if (publisher != nullptr) p.participant->delete_publisher(publisher);
  }
};

TrajectoryPublisher::TrajectoryPublisher(Participant& participant, const config::DdsConfig& cfg)
    : impl_(std::make_unique<Impl>(participant.impl(), cfg)) {
  auto& m = *impl_;
  m.p.agent_filter_class();  // lets this writer evaluate the agents' filters on its side
  m.publisher = detail::ensure_created(m.p.participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT),
                                       "cannot create DDS publisher for trajectories");
  fdds::DataWriterQos wq = m.p.writer_qos(m.publisher, Endpoint::kTrajectory);
  // Writer-side filtering is applied to at most reader_filters_allocation.maximum readers (32 by
  // default, not settable in 2.9's XML): make room for one filtered reader per agent.
  auto& rfa = wq.writer_resource_limits().reader_filters_allocation;
  if (rfa.maximum < 1024u) rfa.maximum = 1024u;
  m.writer = m.publisher->create_datawriter(m.p.topic(Endpoint::kTrajectory), wq, &m.listener,
                                            fdds::StatusMask::publication_matched());
  detail::ensure_created(m.writer, std::string("cannot create DataWriter on ") +
                                       detail::topic_name(Endpoint::kTrajectory) + " (profile " +
                                       detail::writer_profile(Endpoint::kTrajectory) + "): " + detail::refusal_reason(m.p));
}

TrajectoryPublisher::~TrajectoryPublisher() = default;

void TrajectoryPublisher::publish(const core::RawDataset& data, const std::string& run_id) {
  data.validate();
  check_wire_bounds(data);
  detail::check_bounded("run_id", run_id, detail::kMaxRunId);
  auto& w = impl_->out;
  w.agent(data.agent);
  w.run_id(run_id);
  w.state_dim(data.state_dim);
  w.action_dim(data.action_dim);
  w.behaviour(data.behaviour);
  w.states(data.states);
  w.actions(data.actions);
  w.rewards(data.rewards);
  w.next_states(data.next_states);
  if (!impl_->writer->write(&w))
    throw std::runtime_error("DDS write of the trajectory of agent " + std::to_string(data.agent) + " failed");
  runtime::log_debug("trajectory_published", {{"to_agent", data.agent}, {"transitions", data.size()}});
}

int TrajectoryPublisher::matched_readers() const {
  std::lock_guard<std::mutex> lk(impl_->sig.mu);
  return impl_->sig.writer_matched;
}

bool TrajectoryPublisher::wait_for_readers(int count, double timeout_s, const core::StopToken& stop) {
  auto& m = *impl_;
  return detail::wait_logged(
      m.sig, m.p.keepalive, timeout_s, m.cfg.log_interval_s, stop, [&] { return m.sig.writer_matched >= count; },
      [&] {
        runtime::log_info("waiting", {{"for", "trajectory_readers"}, {"matched", matched_readers()}, {"wanted", count}});
      });
}

bool TrajectoryPublisher::wait_acknowledged(double timeout_s, const core::StopToken& stop) {
  auto& m = *impl_;
  const auto deadline = detail::deadline_after(timeout_s);
  auto next_log = detail::deadline_after(m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7);
  for (;;) {
    if (stop.stop_requested()) return false;
    // Fast DDS cannot interrupt wait_for_acknowledgments: 100 ms slices, so a stop is seen in one.
    if (m.writer->wait_for_acknowledgments(detail::to_duration(0.1)) == ReturnCode_t::RETCODE_OK) return true;
    const auto now = Clock::now();
    m.p.keepalive.tick(now);
    if (now >= deadline) return false;
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", "trajectory_acknowledgments"}, {"matched", matched_readers()}});
      next_log = detail::deadline_after(m.cfg.log_interval_s);
    }
  }
}

// ---------------------------------------------------------------------------------------------

struct TrajectorySubscriber::Impl {
  Participant::Impl& p;
  config::DdsConfig cfg;
  std::string run_id;
  int only_agent;
  detail::Mailbox<Wire> box;
  detail::ReaderListener<Wire> listener{box};
  fdds::ContentFilteredTopic* filtered = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::DataReader* reader = nullptr;
  std::map<int, core::RawDataset> got;
  std::atomic<std::uint64_t> rejected{0};

  Impl(Participant::Impl& pi, const config::DdsConfig& c, std::string rid, int a)
      : p(pi), cfg(c), run_id(std::move(rid)), only_agent(a) {}
  ~Impl() {
    if (reader != nullptr) {
      reader->set_listener(nullptr);
      subscriber->delete_datareader(reader);
    }
    if (subscriber != nullptr) p.participant->delete_subscriber(subscriber);
    if (filtered != nullptr) p.participant->delete_contentfilteredtopic(filtered);
  }

  void drain() {
    std::deque<detail::Received<Wire>> samples;
    {
      std::lock_guard<std::mutex> lk(box.mu);
      samples.swap(box.samples);
      box.events.clear();
    }
    for (auto& r : samples) accept(r.data);
  }

  void reject(int agent, const std::string& rid, const std::string& reason, const std::string& what) {
    ++rejected;
    runtime::log_warn("sample_rejected", {{"topic", detail::topic_name(Endpoint::kTrajectory)},
                                          {"reason", reason},
                                          {"for_agent", agent},
                                          {"run_id", rid},
                                          {"detail", what}});
  }

  void accept(Wire& w) {
    if (w.run_id().to_string() != run_id) return reject(w.agent(), w.run_id().to_string(), "wrong_run_id", "expected " + run_id);
    if (only_agent >= 0 && w.agent() != only_agent)
      return reject(w.agent(), w.run_id().to_string(), "other_agent", "expected agent " + std::to_string(only_agent));
    const std::string rid = w.run_id().to_string();
    core::RawDataset d = detail::from_wire(w);
    try {
      d.validate();
    } catch (const core::Error& e) {
      return reject(d.agent, rid, "invalid_dataset", e.what());
    }
    got[d.agent] = std::move(d);
  }
};

TrajectorySubscriber::TrajectorySubscriber(Participant& participant, const config::DdsConfig& cfg,
                                           std::string run_id, int only_agent)
    : impl_(std::make_unique<Impl>(participant.impl(), cfg, std::move(run_id), only_agent)) {
  auto& m = *impl_;
  detail::check_bounded("run_id", m.run_id, detail::kMaxRunId);
  fdds::Topic* topic = m.p.topic(Endpoint::kTrajectory);
  fdds::TopicDescription* description = topic;
  if (only_agent >= 0) {
    m.filtered = m.p.participant->create_contentfilteredtopic(
        m.p.unique_filter_name("fdpe_trajectory_agent_" + std::to_string(only_agent)), topic, "agent = %0",
        {std::to_string(only_agent)}, m.p.agent_filter_class());
    detail::ensure_created(m.filtered, "cannot create the content-filtered trajectory topic");
    description = m.filtered;
  }
  m.subscriber = detail::ensure_created(m.p.participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT),
                                        "cannot create DDS subscriber for trajectories");
  fdds::StatusMask mask = fdds::StatusMask::data_available();
  mask << fdds::StatusMask::subscription_matched();
  m.reader = m.subscriber->create_datareader(description, m.p.reader_qos(m.subscriber, Endpoint::kTrajectory),
                                             &m.listener, mask);
  detail::ensure_created(m.reader, std::string("cannot create DataReader on ") +
                                       detail::topic_name(Endpoint::kTrajectory) + " (profile " +
                                       detail::reader_profile(Endpoint::kTrajectory) + "): " + detail::refusal_reason(m.p));
}

TrajectorySubscriber::~TrajectorySubscriber() = default;

std::optional<core::RawDataset> TrajectorySubscriber::wait_for(int agent, double timeout_s,
                                                               const core::StopToken& stop) {
  auto& m = *impl_;
  core::ensure(m.only_agent < 0 || agent == m.only_agent,
               "this trajectory subscriber filters agent " + std::to_string(m.only_agent) + ", not " +
                   std::to_string(agent));
  const auto start = Clock::now();
  const auto deadline = detail::deadline_after(timeout_s);
  const double interval = m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7;
  auto next_log = detail::deadline_after(interval);
  const core::StopCallback wake(stop, [&m] { detail::notify_under_lock(m.box.mu, m.box.cv); });
  for (;;) {
    m.drain();
    if (auto it = m.got.find(agent); it != m.got.end()) {
      core::RawDataset d = std::move(it->second);  // moved, not copied: N samples of 6 doubles
      m.got.erase(it);
      return d;
    }
    if (stop.stop_requested()) return std::nullopt;
    const auto now = Clock::now();
    const double waited = std::chrono::duration<double>(now - start).count();
    if (now >= deadline) {
      runtime::log_warn("trajectory_timeout", {{"for", "trajectory"},
                                               {"agent", agent},
                                               {"run_id", m.run_id},
                                               {"writers_matched", matched_writers()},
                                               {"waited_s", waited}});
      return std::nullopt;
    }
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", "trajectory"},
                                    {"agent", agent},
                                    {"run_id", m.run_id},
                                    {"writers_matched", matched_writers()},
                                    {"waited_s", waited}});
      next_log = detail::deadline_after(interval);
    }
    const auto ka = m.p.keepalive.tick(now);
    std::unique_lock<std::mutex> lk(m.box.mu);
    m.box.cv.wait_until(lk, std::min({deadline, next_log, ka}),
                        [&] { return !m.box.samples.empty() || stop.stop_requested(); });
  }
}

std::map<int, core::RawDataset> TrajectorySubscriber::received() {
  impl_->drain();
  return impl_->got;
}

std::uint64_t TrajectorySubscriber::rejected() const { return impl_->rejected.load(); }

int TrajectorySubscriber::matched_writers() const {
  std::lock_guard<std::mutex> lk(impl_->box.mu);
  return impl_->box.reader_matched;
}

}  // namespace fdpe::dds
