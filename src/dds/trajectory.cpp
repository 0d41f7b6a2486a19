#include "fdpe/dds/trajectory.hpp"

#include <fastdds/dds/topic/ContentFilteredTopic.hpp>

#include <atomic>
#include <cstdint>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <string>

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
    live_.fetch_add(1, std::memory_order_acq_rel);
  }
  return ReturnCode_t::RETCODE_OK;
}

ReturnCode_t AgentFilterFactory::delete_content_filter(const char*, fdds::IContentFilter* instance) {
  if (instance != nullptr) live_.fetch_sub(1, std::memory_order_acq_rel);
  delete static_cast<AgentFilter*>(instance);
  return ReturnCode_t::RETCODE_OK;
}


}  // namespace detail

// ---------------------------------------------------------------------------------------------

struct TrajectoryPublisher::Impl {
  Participant::Impl& p;
  detail::WriterEndpoint w;
  Wire out;

  /// agent_filter_class() first: it lets this writer evaluate the agents' filters on its side.
  static Participant::Impl& with_filter_class(Participant::Impl& pi) {
    pi.agent_filter_class();
    return pi;
  }
  explicit Impl(Participant::Impl& pi)
      : p(with_filter_class(pi)),
        // Writer-side filtering is applied to at most reader_filters_allocation.maximum readers
        // (32 by default, not settable in 2.9's XML): make room for one filtered reader per agent.
        // Its inline QoS needs room in every fragment, whatever a user's profile says.
        w(pi, Endpoint::kTrajectory, {}, [](fdds::DataWriterQos& wq) {
          auto& rfa = wq.writer_resource_limits().reader_filters_allocation;
          if (rfa.maximum < 1024u) rfa.maximum = 1024u;
          detail::bound_trajectory_fragments(wq);
        }) {
    // Fast DDS 2.9 registers a writer's own throughput controller under the participant's
    // name, which a participant-wide one already holds: the writer then gets the participant's.
    const auto& tc = pi.participant->get_qos().wire_protocol().throughput_controller;
    if (tc.periodMillisecs != 0 && tc.bytesPerPeriod != UINT32_MAX &&
        tc.bytesPerPeriod > detail::kTrajectoryBytesPerPeriod)
      throw std::runtime_error("the participant profile's throughputController (" + std::to_string(tc.bytesPerPeriod) +
                               " bytes per " + std::to_string(tc.periodMillisecs) +
                               " ms) would govern the trajectory writer: above " +
                               std::to_string(detail::kTrajectoryBytesPerPeriod) +
                               " bytes a fragment leaves no room for writer-side filtering and no agent gets a "
                               "large trajectory (docs/dds.md); lower it or remove it");
  }
};

TrajectoryPublisher::TrajectoryPublisher(Participant& participant, const config::DdsConfig&)
    : impl_(std::make_unique<Impl>(participant.impl())) {}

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
  impl_->w.write(&w, "DDS write of the trajectory of agent " + std::to_string(data.agent));
  runtime::log_debug("trajectory_published", {{"to_agent", data.agent}, {"transitions", data.size()}});
}

int TrajectoryPublisher::matched_readers() const { return impl_->w.matched(); }

bool TrajectoryPublisher::wait_for_readers(int count, double timeout_s, const core::StopToken& stop) {
  return impl_->w.wait_matched(count, timeout_s, stop, [&] {
    runtime::log_info("waiting", {{"for", "trajectory_readers"}, {"matched", matched_readers()}, {"wanted", count}});
  });
}

bool TrajectoryPublisher::wait_acknowledged(double timeout_s, const core::StopToken& stop) {
  return impl_->w.wait_acknowledged(timeout_s, stop, "trajectory_acknowledgments");
}

// ---------------------------------------------------------------------------------------------

struct TrajectorySubscriber::Impl {
  Participant::Impl& p;
  config::DdsConfig cfg;
  std::string run_id;
  int only_agent;
  fdds::ContentFilteredTopic* filtered = nullptr;  ///< only_agent >= 0; outlives the reader
  std::optional<detail::ReaderEndpoint<Wire>> reader;
  std::map<int, core::RawDataset> got;
  std::atomic<std::uint64_t> rejected{0};

  Impl(Participant::Impl& pi, const config::DdsConfig& c, std::string rid, int a)
      : p(pi), cfg(c), run_id(std::move(rid)), only_agent(a) {}
  ~Impl() {
    reader.reset();
    if (filtered != nullptr) p.participant->delete_contentfilteredtopic(filtered);
  }

  void drain() {
    for (auto& r : reader->take_all()) accept(r.data);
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
  if (only_agent >= 0) {
    m.filtered = m.p.participant->create_contentfilteredtopic(
        m.p.unique_filter_name("fdpe_trajectory_agent_" + std::to_string(only_agent)), topic, "agent = %0",
        {std::to_string(only_agent)}, m.p.agent_filter_class());
    detail::ensure_created(m.filtered, "cannot create the content-filtered trajectory topic");
  }
  m.reader.emplace(m.p, Endpoint::kTrajectory, std::string(), m.filtered);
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
    m.reader->wait_sample(std::min(deadline, next_log), stop);  // also runs the keepalive when due
  }
}

std::map<int, core::RawDataset> TrajectorySubscriber::received() {
  impl_->drain();
  return impl_->got;
}

std::uint64_t TrajectorySubscriber::rejected() const { return impl_->rejected.load(); }

int TrajectorySubscriber::matched_writers() const { return impl_->reader->matched(); }

}  // namespace fdpe::dds
