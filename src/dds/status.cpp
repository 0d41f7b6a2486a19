#include "fdpe/dds/status.hpp"

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpePubSubTypes.h"
#include "wire.hpp"

namespace fdpe::dds {

using detail::Clock;
using detail::Endpoint;
using Wire = fdpe::wire::AgentStatus;

struct StatusPublisher::Impl {
  int agent;
  detail::WriterEndpoint w;
  Wire out;
  Impl(Participant::Impl& p, int a) : agent(a), w(p, Endpoint::kStatus, detail::agent_partition(a)) {}
};

StatusPublisher::StatusPublisher(Participant& participant, const config::DdsConfig&, int agent)
    : impl_(std::make_unique<Impl>(participant.impl(), agent)) {}

StatusPublisher::~StatusPublisher() = default;

void StatusPublisher::publish(const AgentStatus& s) {
  if (s.agent != impl_->agent)
    throw core::InvalidArgument("the status writer of agent " + std::to_string(impl_->agent) +
                                " cannot publish the status of agent " + std::to_string(s.agent));
  detail::check_bounded("status run_id", s.run_id, detail::kMaxRunId);
  detail::check_bounded("status state", s.state, detail::kMaxState);
  detail::check_bounded("status theta", s.theta.size(), detail::kMaxVector);
  auto& o = impl_->out;
  o.agent(s.agent);
  o.run_id(s.run_id);
  o.incarnation(s.incarnation);
  o.run(s.run);
  o.epoch(s.epoch);
  o.iteration(s.iteration);
  o.state(s.state);
  o.theta(s.theta);
  o.sq_error(s.sq_error);
  o.sq_emp_error(s.sq_emp_error);
  o.timestamp_ns(s.timestamp_ns != 0 ? s.timestamp_ns : detail::now_ns());
  impl_->w.write(&o, "DDS write of the status of agent " + std::to_string(s.agent));
}

int StatusPublisher::matched_readers() const { return impl_->w.matched(); }

bool StatusPublisher::wait_acknowledged(double timeout_s, const core::StopToken& stop) {
  return impl_->w.wait_acknowledged(timeout_s, stop, "status_acknowledgments");
}

struct StatusSubscriber::Impl {
  config::DdsConfig cfg;
  std::string run_id;
  detail::ReaderEndpoint<Wire> r;
  StatusMap map;
  Participant::Impl& p;
  std::uint64_t rejected = 0;
  Impl(Participant::Impl& pi, const config::DdsConfig& c, std::string rid)
      : cfg(c), run_id(std::move(rid)), r(pi, Endpoint::kStatus, detail::kAllAgentPartitions), p(pi) {}

  /// Moves queued statuses into the map; true when something changed.
  bool drain() {
    bool changed = false;
    for (auto& rec : r.take_all()) {
      Wire& w = rec.data;
      if (!run_id.empty() && w.run_id().to_string() != run_id) {
        runtime::log_debug("sample_ignored", {{"topic", detail::topic_name(Endpoint::kStatus)},
                                              {"reason", "other_run_id"},
                                              {"run_id", w.run_id().to_string()}});
        continue;
      }
      // Bound to the writer: its partition names the one agent it may speak for.
      const int owner = p.discovery.agent_of(rec.writer);
      if (owner != w.agent()) {
        if (++rejected <= 20 || rejected % 1000 == 0)
          runtime::log_warn("sample_rejected", {{"topic", detail::topic_name(Endpoint::kStatus)},
                                                {"reason", "sender_mismatch"},
                                                {"sender", w.agent()},
                                                {"writer_partition_agent", owner},
                                                {"rejected_total", rejected}});
        continue;
      }
      AgentStatus s = detail::from_wire(w);
      map[s.agent] = std::move(s);
      changed = true;
    }
    return changed;
  }
};

StatusSubscriber::StatusSubscriber(Participant& participant, const config::DdsConfig& cfg, std::string run_id)
    : impl_(std::make_unique<Impl>(participant.impl(), cfg, std::move(run_id))) {}

StatusSubscriber::~StatusSubscriber() = default;

const StatusSubscriber::StatusMap& StatusSubscriber::latest() {
  impl_->drain();
  return impl_->map;
}

bool StatusSubscriber::wait_until(const std::function<bool(const StatusMap&)>& pred, double timeout_s,
                                  const core::StopToken& stop, const std::string& what) {
  auto& m = *impl_;
  const auto start = Clock::now();
  const auto deadline = detail::deadline_after(timeout_s);
  const double interval = m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7;
  auto next_log = detail::deadline_after(interval);
  bool first = true;
  for (;;) {
    if (m.drain() || first) {
      if (pred(m.map)) return true;
      first = false;
    }
    if (stop.stop_requested()) return false;
    const auto now = Clock::now();
    if (now >= deadline) return false;
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", what},
                                    {"agents_reporting", m.map.size()},
                                    {"writers_matched", m.r.matched()},
                                    {"waited_s", std::chrono::duration<double>(now - start).count()}});
      next_log = detail::deadline_after(interval);
    }
    m.r.wait_sample(std::min(deadline, next_log), stop);
  }
}

int StatusSubscriber::matched_writers() const { return impl_->r.matched(); }

}  // namespace fdpe::dds
