#include "wire.hpp"

#include <cstdint>
#include <cstring>
#include <type_traits>
#include <utility>

namespace fdpe::dds::detail {

namespace {

// The value a received enum member holds, read as the integer the generated deserializer stored
// (loading it as the enum type is undefined behaviour when a peer sent an unknown value).
template <class Enum>
std::uint32_t raw(const Enum& member) {
  static_assert(std::is_enum_v<Enum> && sizeof(Enum) == sizeof(std::uint32_t), "an IDL enum travels as 32 bits");
  std::uint32_t v = 0;
  std::memcpy(&v, &member, sizeof v);
  return v;
}

/// False for an enumerator this build does not know (a newer or hostile sender).
bool from_wire(std::uint32_t k, net::MessageKind& out) {
  switch (k) {
    case wire::VECTOR: out = net::MessageKind::kVector; return true;
    case wire::HELLO: out = net::MessageKind::kHello; return true;
    case wire::RESEND: out = net::MessageKind::kResend; return true;
    default: return false;
  }
}

bool from_wire(std::uint32_t p, net::PeerPhase& out) {
  switch (p) {
    case wire::STARTING: out = net::PeerPhase::kStarting; return true;
    case wire::RUNNING: out = net::PeerPhase::kRunning; return true;
    case wire::FINISHED: out = net::PeerPhase::kFinished; return true;
    case wire::FAILED: out = net::PeerPhase::kFailed; return true;
    default: return false;
  }
}

}  // namespace

bool from_wire(wire::CombineMessage& w, net::PeerMessage& out) {
  // w.kind() and w.phase() on a non-const sample return references: no load of the enum.
  if (!from_wire(raw(w.kind()), out.kind) || !from_wire(raw(w.phase()), out.phase)) return false;
  out.agent = w.agent();
  out.run_id = w.run_id().to_string();
  out.incarnation = w.incarnation();
  out.round = w.round();
  out.tag = core::IterationTag{w.run(), w.epoch(), w.iteration()};
  out.phi = std::move(w.phi());
  out.fingerprint = w.fingerprint();
  out.protocol = w.protocol();
  out.software = w.software().to_string();
  out.target = w.target();
  out.cause = w.cause();
  out.lockstep = w.lockstep();
  out.repeat = w.repeat();
  out.heard.clear();
  for (auto& h : w.heard()) {
    net::PeerRef ref{h.agent(), h.incarnation(), net::PeerPhase::kStarting};
    if (!from_wire(raw(h.phase()), ref.phase)) continue;
    out.heard.push_back(ref);
  }
  return true;
}

core::RawDataset from_wire(wire::Trajectory& w) {
  core::RawDataset d;
  d.agent = w.agent();
  d.state_dim = w.state_dim();
  d.action_dim = w.action_dim();
  d.behaviour = std::move(w.behaviour());
  d.states = std::move(w.states());
  d.actions = std::move(w.actions());
  d.rewards = std::move(w.rewards());
  d.next_states = std::move(w.next_states());
  return d;
}

AgentStatus from_wire(wire::AgentStatus& w) {
  AgentStatus s;
  s.agent = w.agent();
  s.run_id = w.run_id().to_string();
  s.incarnation = w.incarnation();
  s.run = w.run();
  s.epoch = w.epoch();
  s.iteration = w.iteration();
  s.state = w.state();
  s.theta = std::move(w.theta());
  s.sq_error = w.sq_error();
  s.sq_emp_error = w.sq_emp_error();
  s.timestamp_ns = w.timestamp_ns();
  return s;
}

Reference from_wire(wire::Reference& w) {
  Reference r;
  r.run_id = w.run_id().to_string();
  r.theta_o = std::move(w.theta_o());
  r.theta_emp = std::move(w.theta_emp());
  r.omega_emp = std::move(w.omega_emp());
  return r;
}

}  // namespace fdpe::dds::detail
