#include "fdpe/dds/reference.hpp"

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpePubSubTypes.h"
#include "wire.hpp"

namespace fdpe::dds {

using detail::Clock;
using detail::Endpoint;
using Wire = fdpe::wire::Reference;

struct ReferencePublisher::Impl {
  detail::WriterEndpoint w;
  Wire out;
  explicit Impl(Participant::Impl& p) : w(p, Endpoint::kReference) {}
};

ReferencePublisher::ReferencePublisher(Participant& participant, const config::DdsConfig&)
    : impl_(std::make_unique<Impl>(participant.impl())) {}

ReferencePublisher::~ReferencePublisher() = default;

void ReferencePublisher::publish(const Reference& r) {
  detail::check_bounded("reference run_id", r.run_id, detail::kMaxRunId);
  detail::check_bounded("reference theta_o", r.theta_o.size(), detail::kMaxVector);
  detail::check_bounded("reference theta_emp", r.theta_emp.size(), detail::kMaxVector);
  detail::check_bounded("reference omega_emp", r.omega_emp.size(), detail::kMaxVector);
  auto& o = impl_->out;
  o.run_id(r.run_id);
  o.theta_o(r.theta_o);
  o.theta_emp(r.theta_emp);
  o.omega_emp(r.omega_emp);
  impl_->w.write(&o, "DDS write of the reference of run " + r.run_id);
}

int ReferencePublisher::matched_readers() const { return impl_->w.matched(); }

bool ReferencePublisher::wait_acknowledged(double timeout_s, const core::StopToken& stop) {
  return impl_->w.wait_acknowledged(timeout_s, stop, "reference_acknowledgments");
}

struct ReferenceSubscriber::Impl {
  config::DdsConfig cfg;
  std::string run_id;
  detail::ReaderEndpoint<Wire> r;
  std::optional<Reference> last;
  Impl(Participant::Impl& p, const config::DdsConfig& c, std::string rid)
      : cfg(c), run_id(std::move(rid)), r(p, Endpoint::kReference) {}

  void drain() {
    for (auto& rec : r.take_all()) {
      Wire& w = rec.data;
      if (w.run_id().to_string() != run_id) continue;  // keyed by run_id: other runs' references are not ours
      Reference ref = detail::from_wire(w);
      last = std::move(ref);
    }
  }
};

ReferenceSubscriber::ReferenceSubscriber(Participant& participant, const config::DdsConfig& cfg, std::string run_id)
    : impl_(std::make_unique<Impl>(participant.impl(), cfg, std::move(run_id))) {}

ReferenceSubscriber::~ReferenceSubscriber() = default;

std::optional<Reference> ReferenceSubscriber::latest() {
  impl_->drain();
  return impl_->last;
}

std::optional<Reference> ReferenceSubscriber::wait_for(double timeout_s, const core::StopToken& stop) {
  auto& m = *impl_;
  const auto deadline = detail::deadline_after(timeout_s);
  const double interval = m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7;
  auto next_log = detail::deadline_after(interval);
  for (;;) {
    m.drain();
    if (m.last) return m.last;
    if (stop.stop_requested()) return std::nullopt;
    const auto now = Clock::now();
    if (now >= deadline) return std::nullopt;
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", "reference"}, {"run_id", m.run_id}, {"writers_matched", m.r.matched()}});
      next_log = detail::deadline_after(interval);
    }
    m.r.wait_sample(std::min(deadline, next_log), stop);
  }
}

}  // namespace fdpe::dds
