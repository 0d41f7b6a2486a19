#include "fdpe/net/protocol.hpp"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"

namespace fdpe::net {

namespace {

constexpr std::uint64_t kRejectLogBurst = 20;  // per reason: log every rejection up to this many, then 1 in 1000
constexpr double kMaxBackoffFactor = 8.0;

Clock::duration seconds(double s) {
  if (!(s < 1e9)) return Clock::duration::max() / 4;
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

double since(TimePoint from, TimePoint now) { return std::chrono::duration<double>(now - from).count(); }

nlohmann::json tag_json(const core::IterationTag& t) {
  return {{"run", t.run}, {"epoch", t.epoch}, {"iteration", t.iteration}};
}

bool all_finite(const std::vector<double>& v) {
  return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
}

}  // namespace

const char* to_string(MessageKind k) {
  switch (k) {
    case MessageKind::kVector: return "vector";
    case MessageKind::kHello: return "hello";
    case MessageKind::kResend: return "resend";
  }
  return "?";
}

const char* to_string(PeerPhase p) {
  switch (p) {
    case PeerPhase::kStarting: return "starting";
    case PeerPhase::kRunning: return "running";
    case PeerPhase::kFinished: return "finished";
    case PeerPhase::kFailed: return "failed";
  }
  return "?";
}

std::uint64_t make_incarnation(std::uint32_t restart_count, std::uint32_t random_bits) {
  // Never 0: 0 means "not heard yet".
  return (static_cast<std::uint64_t>(restart_count) << 32) | (random_bits == 0 ? 1u : random_bits);
}

PeerProtocol::PeerProtocol(PeerIdentity self, std::vector<int> neighbours, int dim, core::RoundSchedule schedule,
                           ProtocolOptions options, PeerTransport& transport)
    : self_(std::move(self)),
      neighbours_(std::move(neighbours)),
      dim_(dim),
      schedule_(schedule),
      opt_(options),
      transport_(transport),
      buffer_(neighbours_, dim, options.retention, 1) {
  core::ensure(self_.agent >= 0, "agent id must be >= 0 (got " + std::to_string(self_.agent) + ")");
  core::ensure(self_.incarnation != 0, "agent " + std::to_string(self_.agent) + ": incarnation must not be 0");
  core::ensure(schedule_.rounds() > 0, "agent " + std::to_string(self_.agent) + ": empty round schedule");
  core::ensure(opt_.replay_batch >= 1 && opt_.retention >= 2, "protocol: replay_batch >= 1 and retention >= 2");
  core::ensure(opt_.retransmit_factor > 0 && opt_.retransmit_factor_max >= opt_.retransmit_factor,
               "protocol: 0 < retransmit_factor <= retransmit_factor_max");
  retransmit_factor_ = opt_.retransmit_factor;
  for (std::size_t i = 0; i < neighbours_.size(); ++i) {
    core::ensure(neighbours_[i] >= 0 && neighbours_[i] != self_.agent,
                 "neighbour ids must be >= 0 and differ from the agent's own (got " + std::to_string(neighbours_[i]) +
                     ")");
    Peer p;
    p.agent = neighbours_[i];
    peers_.push_back(p);
  }
}

core::IterationTag PeerProtocol::tag_of(std::int64_t round) const { return schedule_.tag(round); }

void PeerProtocol::end_run_at(std::uint32_t run, std::int64_t epochs) {
  const std::int64_t before = schedule_.rounds();
  schedule_.end_run_at(run, epochs);
  runtime::log_debug("run_ends_early", {{"run", run}, {"epochs", epochs}, {"rounds", schedule_.rounds()}, {"before", before}});
}

PeerProtocol::Peer* PeerProtocol::peer(int agent) {
  const auto it = std::lower_bound(neighbours_.begin(), neighbours_.end(), agent);
  if (it == neighbours_.end() || *it != agent) return nullptr;
  return &peers_[static_cast<std::size_t>(it - neighbours_.begin())];
}

// ---- inputs ---------------------------------------------------------------------------------

void PeerProtocol::reject(const char* reason, const PeerMessage& m, const char* detail) {
  // Every drop has its own counter; outside_window is counted by the caller.
  const bool window = std::string(reason) == "outside_window";
  const std::uint64_t n = window ? counters_.outside_window : ++counters_.rejected;
  const std::uint64_t of_reason = ++rejected_by_reason_[reason];
  if (of_reason > kRejectLogBurst && of_reason % 1000 != 0) return;
  nlohmann::json f = {{"reason", reason},
                      {"kind", to_string(m.kind)},
                      {"sender", m.agent},
                      {"tag", tag_json(m.tag)},
                      {window ? "outside_window_total" : "rejected_total", n}};
  if (detail != nullptr) f["detail"] = detail;
  runtime::log_warn("sample_rejected", f);
}

void PeerProtocol::on_message(const PeerMessage& m, TimePoint now) {
  if (m.run_id != self_.run_id) return reject("wrong_run_id", m, m.run_id.c_str());
  Peer* pp = peer(m.agent);
  if (pp == nullptr) return reject("not_a_neighbour", m);
  Peer& p = *pp;
  if (m.incarnation == 0) return reject("no_incarnation", m);
  if (m.incarnation < p.incarnation) return reject("old_incarnation", m);
  if (m.incarnation > p.incarnation) {
    // A new incarnation introduces itself with a hello (it writes one before anything else, on
    // the same writer); anything else from an incarnation we have not met is not taken.
    if (m.kind != MessageKind::kHello) return reject("unknown_incarnation", m);
    adopt(p, m.incarnation, now);
  }
  p.last_heard = now;
  switch (m.kind) {
    case MessageKind::kVector: return on_vector(p, m, now);
    case MessageKind::kHello: return on_hello(p, m, now);
    case MessageKind::kResend: return on_resend(p, m, now);
  }
  reject("unknown_kind", m);
}

void PeerProtocol::adopt(Peer& p, std::uint64_t incarnation, TimePoint now) {
  const bool rejoin = p.incarnation != 0;
  if (rejoin) {
    ++counters_.rejoins;
    runtime::log_info("peer_rejoined", {{"neighbour", p.agent},
                                        {"incarnation", incarnation},
                                        {"previous", p.incarnation},
                                        {"was_alive", p.alive && !p.left}});
  } else {
    runtime::log_debug("peer_hello", {{"neighbour", p.agent}, {"incarnation", incarnation}});
  }
  p.incarnation = incarnation;
  p.phase = PeerPhase::kStarting;
  p.cause = -1;
  p.heard_us = false;
  p.saw_our_finish = false;
  p.alive = true;
  p.left = false;
  p.position = -1;
  p.latest = -1;
  p.rejoined_at = now;
  p.req_round = -1;
  p.req_sent = false;
  p.backoff_s = 0.0;
  p.pushed_from = -1;
  p.last_served = -1;
  hello_owed_ = true;  // tell the new incarnation who we are
}

void PeerProtocol::on_vector(Peer& p, const PeerMessage& m, TimePoint now) {
  (void)now;
  // The round number is the one on the message (the tag is for people): a neighbour that knows
  // of a run that stopped early, which this agent has not decided yet (it is catching up after a
  // restart), numbers its rounds as this agent will.
  if (!(m.round >= 0 && m.round < schedule_.rounds())) return reject("bad_round", m);
  if (m.phi.size() != static_cast<std::size_t>(dim_)) return reject("wrong_length", m);
  if (!all_finite(m.phi)) return reject("non_finite", m);
  const std::int64_t round = m.round;
  const Admission a = buffer_.offer(p.agent, round, m.phi.data(), m.phi.size());
  if (a == Admission::kAccepted || a == Admission::kDuplicate) p.latest = std::max(p.latest, round);
  switch (a) {
    case Admission::kAccepted:
      ++counters_.accepted;
      if (m.repeat) repeated_upto_ = std::max(repeated_upto_, round);
      return;
    case Admission::kDuplicate:
      ++counters_.duplicates;
      runtime::log_debug("sample_dropped", {{"reason", "duplicate"}, {"sender", p.agent}, {"tag", tag_json(m.tag)}});
      return;
    case Admission::kStale:
      ++counters_.stale;
      runtime::log_debug("sample_dropped", {{"reason", "stale"}, {"sender", p.agent}, {"tag", tag_json(m.tag)}});
      return;
    case Admission::kOutsideWindow:
      ++counters_.outside_window;
      return reject("outside_window", m, ("window ends at round " + std::to_string(buffer_.window_end(p.agent))).c_str());
    case Admission::kReplayMismatch:
      ++counters_.replay_mismatches;
      if (failure_ == Failure::kNone) failure_ = Failure::kReplayMismatch;
      failed_agent_ = p.agent;
      runtime::log_error("replay_mismatch", {{"neighbour", p.agent},
                                             {"incarnation", m.incarnation},
                                             {"tag", tag_json(m.tag)},
                                             {"detail", "a re-sent vector differs from the one received before"}});
      return;
    case Admission::kUnknownSender:
    case Admission::kWrongLength: return reject(to_string(a), m);
  }
}

void PeerProtocol::on_hello(Peer& p, const PeerMessage& m, TimePoint now) {
  if (m.protocol != self_.protocol) {
    if (failure_ == Failure::kNone) {
      const std::string theirs = m.software.empty() ? std::string("an unknown FDPE build") : m.software;
      const std::string ours = self_.software.empty() ? std::string("this build") : self_.software;
      runtime::log_error("protocol_mismatch",
                         {{"neighbour", p.agent},
                          {"protocol", m.protocol},
                          {"software", theirs},
                          {"ours", self_.protocol},
                          {"our_software", ours},
                          {"detail", "neighbour " + std::to_string(p.agent) + " runs " + theirs + ", combine protocol " +
                                         std::to_string(m.protocol) + "; this agent runs " + ours +
                                         ", combine protocol " + std::to_string(self_.protocol) +
                                         ": every agent of a swarm must run one FDPE protocol"}});
      failure_ = Failure::kProtocolMismatch;
    }
    failed_agent_ = p.agent;
    return;
  }
  if (m.fingerprint != self_.fingerprint) {
    if (failure_ == Failure::kNone)
      runtime::log_error("config_mismatch", {{"neighbour", p.agent},
                                             {"fingerprint", m.fingerprint},
                                             {"ours", self_.fingerprint},
                                             {"detail", "the neighbour runs another configuration (swarm, topology, "
                                                        "scenario or algorithm section differs)"}});
    if (failure_ == Failure::kNone) failure_ = Failure::kConfigMismatch;
    failed_agent_ = p.agent;
    return;
  }
  if (m.lockstep != opt_.lockstep) {
    if (failure_ == Failure::kNone)
      runtime::log_error("config_mismatch", {{"neighbour", p.agent},
                                             {"combine_protocol", m.lockstep ? "lockstep" : "reliable"},
                                             {"ours", opt_.lockstep ? "lockstep" : "reliable"},
                                             {"detail", "the neighbour runs another dds.combine_protocol: every agent "
                                                        "of a swarm must use the same one"}});
    if (failure_ == Failure::kNone) failure_ = Failure::kConfigMismatch;
    failed_agent_ = p.agent;
    return;
  }
  const PeerPhase before = p.phase;
  p.phase = m.phase;
  p.cause = m.cause;
  p.position = m.round >= 0 && m.round <= schedule_.rounds() ? m.round : -1;
  bool listed = false;
  for (const auto& r : m.heard) {
    if (r.agent != self_.agent || r.incarnation != self_.incarnation) continue;
    listed = true;
    p.saw_our_finish = r.phase == PeerPhase::kFinished;
    // It has an older picture of us than the one we now have: update it.
    if (r.phase != phase_) hello_owed_ = true;
  }
  p.heard_us = listed;
  if (!listed) hello_owed_ = true;
  if (m.phase == PeerPhase::kFailed && before != PeerPhase::kFailed)
    runtime::log_error("peer_failed", {{"neighbour", p.agent}, {"cause", m.cause}});
  // Our picture of it changed: tell it (its end barrier waits until we have seen its finish).
  if (m.phase != before) hello_owed_ = true;
  // A neighbour that resumed behind us (it restarted from a checkpoint) needs our vectors from its
  // position: push them once it has heard us, which proves that our writer reaches its reader.
  // (At a fresh start, position 0, it gets round 0 the normal way.)
  if (listed && p.phase == PeerPhase::kStarting && p.position > 0 && p.position < sent_end() &&
      p.pushed_from != p.position) {
    p.pushed_from = p.position;
    replay(p, p.position, now);
  }
}

void PeerProtocol::on_resend(Peer& p, const PeerMessage& m, TimePoint now) {
  if (m.target != self_.agent && m.target != -1) return;
  if (!(m.round >= 0 && m.round < schedule_.rounds())) return reject("bad_round", m);
  if (opt_.lockstep) note_repair(now);  // it lost something of ours: the link is not quiet
  const std::int64_t from = m.round;
  // A repeated request for the same rounds within half a hello interval is answered once.
  if (from == p.last_served && now - p.last_served_at < seconds(opt_.hello_interval_s / 2)) return;
  replay(p, from, now);
}

void PeerProtocol::replay(Peer& p, std::int64_t from, TimePoint now) {
  p.last_served = from;
  p.last_served_at = now;
  if (from >= sent_end()) return;  // not computed yet: it comes with the normal flow
  if (from < sent_first_) {
    runtime::log_warn("replay_unavailable", {{"neighbour", p.agent},
                                             {"from", tag_json(tag_of(from))},
                                             {"oldest_kept", sent_.empty() ? nlohmann::json(nullptr) : tag_json(tag_of(sent_first_))},
                                             {"retention", opt_.retention}});
    from = sent_first_;
  }
  const std::int64_t end = std::min(sent_end(), from + opt_.replay_batch);
  counters_.replayed += resend(from, end);
  runtime::log_debug("replay_served", {{"neighbour", p.agent}, {"from", tag_json(tag_of(from))}, {"rounds", end - from}});
}

std::uint64_t PeerProtocol::resend(std::int64_t from, std::int64_t end) {
  PeerMessage v;
  v.kind = MessageKind::kVector;
  v.agent = self_.agent;
  v.run_id = self_.run_id;
  v.incarnation = self_.incarnation;
  v.repeat = true;
  for (std::int64_t r = from; r < end; ++r) {
    v.round = r;
    v.tag = tag_of(r);
    v.phi = sent_[static_cast<std::size_t>(r - sent_first_)];
    transport_.send(v);
  }
  return static_cast<std::uint64_t>(std::max<std::int64_t>(0, end - from));
}

void PeerProtocol::on_liveliness(int agent, std::uint64_t incarnation, bool alive, TimePoint now) {
  Peer* p = peer(agent);
  if (p == nullptr || incarnation != p->incarnation || p->incarnation == 0 || p->alive == alive) return;
  p->alive = alive;
  if (!alive) {
    p->lost_since = now;
    if (p->phase != PeerPhase::kFinished && p->phase != PeerPhase::kFailed)
      runtime::log_warn("peer_lost", {{"neighbour", agent},
                                      {"reason", "liveliness_lost"},
                                      {"waiting_for_rejoin_s", opt_.rejoin_timeout_s}});
  } else {
    p->last_heard = now;
    runtime::log_info("peer_recovered", {{"neighbour", agent}, {"lost_s", since(p->lost_since, now)}});
  }
}

void PeerProtocol::on_left(int agent, std::uint64_t incarnation, TimePoint now) {
  Peer* p = peer(agent);
  if (p == nullptr || incarnation != p->incarnation || p->incarnation == 0 || p->left) return;
  p->left = true;
  p->lost_since = now;
  if (p->phase == PeerPhase::kFinished || p->phase == PeerPhase::kFailed) {
    runtime::log_debug("peer_left", {{"neighbour", agent}, {"phase", to_string(p->phase)}});
  } else {
    runtime::log_warn("peer_lost", {{"neighbour", agent}, {"reason", "left"}, {"waiting_for_rejoin_s", opt_.rejoin_timeout_s}});
  }
}

// ---- outputs --------------------------------------------------------------------------------

void PeerProtocol::send_hello(TimePoint now) {
  PeerMessage h;
  h.kind = MessageKind::kHello;
  h.agent = self_.agent;
  h.run_id = self_.run_id;
  h.incarnation = self_.incarnation;
  h.fingerprint = self_.fingerprint;
  h.protocol = self_.protocol;
  h.software = self_.software;
  h.phase = phase_;
  h.cause = phase_ == PeerPhase::kFailed ? lost_agent_ : -1;
  h.lockstep = opt_.lockstep;
  // Position: the next round this agent will publish (it published every round before it).
  h.round = std::clamp<std::int64_t>(started_ ? sent_end() : 0, 0, schedule_.rounds());
  h.tag = tag_of(h.round);
  for (const auto& p : peers_)
    if (p.incarnation != 0) h.heard.push_back(PeerRef{p.agent, p.incarnation, p.phase});
  transport_.send(h);
  ++counters_.hellos;
  last_hello_ = now;
  hello_owed_ = false;
  any_hello_sent_ = true;
}

void PeerProtocol::flush_hello(TimePoint now, bool periodic) {
  if (hello_owed_ || !any_hello_sent_) {
    send_hello(now);
  } else if (periodic && now - last_hello_ >= seconds(opt_.hello_interval_s)) {
    send_hello(now);
  }
  if (periodic) schedule(last_hello_ + seconds(opt_.hello_interval_s));
}

void PeerProtocol::maybe_log_waiting(const char* what, const std::vector<int>& missing, TimePoint now) {
  if (opt_.log_interval_s <= 0) return;
  if (now >= next_log_) {
    nlohmann::json f = {{"for", what}, {"missing", missing}, {"waited_s", since(wait_since_, now)}};
    if (floor_ >= 0 && std::string(what) == "neighbour_vectors") f["tag"] = tag_json(tag_of(floor_));
    nlohmann::json lost = nlohmann::json::array();
    for (int n : missing) {
      const Peer* p = peer(n);
      if (p == nullptr) continue;
      if (!p->alive || p->left)
        lost.push_back({{"neighbour", n}, {"lost_s", since(p->lost_since, now)}, {"rejoin_timeout_s", opt_.rejoin_timeout_s}});
    }
    if (!lost.empty()) f["rejoin"] = lost;
    runtime::log_info("waiting", f);
    next_log_ = now + seconds(opt_.log_interval_s);
  }
  schedule(next_log_);
}

core::ExchangeStatus PeerProtocol::give_up(core::ExchangeStatus s, int agent, int cause, TimePoint now) {
  lost_agent_ = cause >= 0 ? cause : agent;
  // Neighbours fail fast instead of waiting for us. A finished agent stays finished: it owes
  // nothing to anyone.
  if (phase_ != PeerPhase::kFinished) {
    phase_ = PeerPhase::kFailed;
    send_hello(now);
  }
  return s;
}

core::ExchangeStatus PeerProtocol::check_lost(const std::vector<int>& who, TimePoint now, const char* waiting_for) {
  if (failure_ != Failure::kNone) {
    lost_agent_ = failed_agent_;
    if (phase_ != PeerPhase::kFinished) {
      phase_ = PeerPhase::kFailed;
      send_hello(now);
    }
    const char* reason = failure_ == Failure::kReplayMismatch ? "replay_mismatch"
                         : failure_ == Failure::kConfigMismatch   ? "config_mismatch"
                         : failure_ == Failure::kProtocolMismatch ? "protocol_mismatch"
                                                                  : "out_of_reach";
    runtime::log_error("exchange_failed", {{"for", waiting_for}, {"neighbour", failed_agent_}, {"reason", reason}});
    return core::ExchangeStatus::kFailed;
  }
  for (int n : who) {
    Peer& p = *peer(n);
    if (p.phase == PeerPhase::kFailed) {
      runtime::log_error("exchange_failed", {{"for", waiting_for},
                                             {"peer_lost", p.cause >= 0 ? p.cause : n},
                                             {"reason", "neighbour_failed"},
                                             {"neighbour", n}});
      return give_up(core::ExchangeStatus::kPeerLost, n, p.cause, now);
    }
    if (p.incarnation != 0 && (!p.alive || p.left)) {
      // Liveliness is Fast DDS's view of the neighbour, and on a starved host it can lapse and,
      // seen from one reader, not come back while the neighbour's messages still arrive (K=100
      // on 2 cores, 2026-12-24). A neighbour we keep hearing from lives: for a liveliness loss
      // the rejoin timeout counts from its last message. One that left has no endpoints to send.
      const TimePoint from = p.left ? p.lost_since : std::max(p.lost_since, p.last_heard);
      const TimePoint until = from + seconds(opt_.rejoin_timeout_s);
      if (now >= until) {
        runtime::log_error("exchange_failed", {{"for", waiting_for},
                                               {"peer_lost", n},
                                               {"reason", p.left ? "left" : "liveliness_lost"},
                                               {"lost_s", since(p.lost_since, now)},
                                               {"silent_s", since(p.last_heard, now)},
                                               {"rejoin_timeout_s", opt_.rejoin_timeout_s}});
        return give_up(core::ExchangeStatus::kPeerLost, n, -1, now);
      }
      schedule(until);
    }
  }
  return core::ExchangeStatus::kOk;
}

// ---- the session ----------------------------------------------------------------------------

core::ExchangeStatus PeerProtocol::start(std::int64_t resume, TimePoint now) {
  next_deadline_ = TimePoint::max();
  if (!started_) {
    core::ensure(resume >= 0 && resume <= schedule_.rounds(),
                 "agent " + std::to_string(self_.agent) + ": resume round " + std::to_string(resume) + " out of range");
    started_ = true;
    resume_ = resume;
    started_at_ = wait_since_ = now;
    next_log_ = now + seconds(opt_.log_interval_s);
    buffer_.reset(resume);
    floor_ = -1;
    if (have_restored_) {
      sent_first_ = restored_.sent_first;
      sent_.assign(restored_.sent.begin(), restored_.sent.end());
      for (auto& lane : restored_.received)
        for (std::size_t i = 0; i < lane.rounds.size(); ++i) {
          const std::int64_t r = lane.first + static_cast<std::int64_t>(i);
          if (!lane.rounds[i].empty() && r < resume && r >= resume - opt_.retention && peer(lane.agent) != nullptr)
            buffer_.retain(lane.agent, r, std::move(lane.rounds[i]));
        }
      restored_ = State{};
      core::ensure(sent_end() == resume || sent_.empty(),
                   "agent " + std::to_string(self_.agent) + ": saved exchange state ends at round " +
                       std::to_string(sent_end()) + ", not at the resume round " + std::to_string(resume));
      if (sent_.empty()) sent_first_ = resume;
    } else {
      sent_first_ = resume;
      sent_.clear();
    }
    // Neighbours may be ahead of a resumed agent by up to the retention: let them replay it.
    if (resume > 0)
      for (int n : neighbours_) buffer_.open(n, resume + opt_.retention);
    phase_ = resume >= schedule_.rounds() ? PeerPhase::kFinished : PeerPhase::kStarting;
  }
  if (phase_ == PeerPhase::kFinished) {
    // Every round is done: nothing to collect, so no handshake. The end barrier meets whoever is
    // still there (and serves their replays).
    flush_hello(now, false);
    return core::ExchangeStatus::kOk;
  }
  flush_hello(now, true);
  std::vector<int> missing;
  for (const auto& p : peers_)
    if (p.incarnation == 0 || !p.heard_us) missing.push_back(p.agent);
  const auto lost = check_lost(neighbours_, now, "neighbour_handshake");
  if (lost != core::ExchangeStatus::kOk) return lost;
  if (missing.empty()) {
    // A neighbour that has published further than it keeps cannot replay what we need.
    for (const auto& p : peers_) {
      if (p.position - resume_ <= opt_.retention) continue;
      failure_ = Failure::kOutOfReach;
      failed_agent_ = p.agent;
      runtime::log_error("out_of_reach", {{"neighbour", p.agent},
                                          {"neighbour_at", tag_json(tag_of(std::min(p.position, schedule_.rounds())))},
                                          {"resume", tag_json(tag_of(resume_))},
                                          {"retention_rounds", opt_.retention},
                                          {"hint", "this agent's checkpoint is older than what its neighbours keep; "
                                                   "restart the whole swarm with --fresh"}});
      return check_lost(neighbours_, now, "neighbour_handshake");
    }
    if (phase_ == PeerPhase::kStarting) phase_ = PeerPhase::kRunning;
    hello_owed_ = true;  // tell them we run
    flush_hello(now, false);
    runtime::log_info("neighbours_matched", {{"neighbours", neighbours_},
                                             {"waited_s", since(started_at_, now)},
                                             {"resume", tag_json(tag_of(std::min(resume_, schedule_.rounds())))}});
    next_deadline_ = TimePoint::max();
    return core::ExchangeStatus::kOk;
  }
  const TimePoint deadline = started_at_ + seconds(opt_.start_timeout_s);
  if (now >= deadline) {
    nlohmann::json not_heard = nlohmann::json::array(), not_heard_us = nlohmann::json::array();
    for (const auto& p : peers_) {
      if (p.incarnation == 0) not_heard.push_back(p.agent);
      else if (!p.heard_us) not_heard_us.push_back(p.agent);
    }
    runtime::log_error("matching_timeout", {{"for", "neighbour_handshake"},
                                            {"not_heard", not_heard},
                                            {"not_hearing_us", not_heard_us},
                                            {"neighbours", neighbours_},
                                            {"timeout_s", opt_.start_timeout_s}});
    return give_up(core::ExchangeStatus::kTimeout, missing.front(), -1, now);
  }
  schedule(deadline);
  maybe_log_waiting("neighbour_handshake", missing, now);
  return core::ExchangeStatus::kPending;
}

void PeerProtocol::publish(std::int64_t round, const std::vector<double>& phi, TimePoint now) {
  (void)now;
  if (phi.size() != static_cast<std::size_t>(dim_))
    throw core::InvalidArgument("phi must have " + std::to_string(dim_) + " entries (got " + std::to_string(phi.size()) +
                                ")");
  if (round != sent_end())
    throw core::InvalidArgument("agent " + std::to_string(self_.agent) + ": publish of round " + std::to_string(round) +
                                " out of order (next is " + std::to_string(sent_end()) + ")");
  if (phase_ == PeerPhase::kStarting) phase_ = PeerPhase::kRunning;
  // Our next collect is this round, so neighbours may now send the one after it: move the
  // buffer's window before anything else arrives (the messages are drained before collect()).
  if (round > buffer_.floor()) buffer_.seek(round);
  sent_.push_back(phi);
  while (static_cast<std::int64_t>(sent_.size()) > opt_.retention) {
    sent_.pop_front();
    ++sent_first_;
  }
  PeerMessage v;
  v.kind = MessageKind::kVector;
  v.agent = self_.agent;
  v.run_id = self_.run_id;
  v.incarnation = self_.incarnation;
  v.round = round;
  v.tag = tag_of(round);
  v.phi = phi;
  transport_.send(v);
  ++counters_.published;
}

core::ExchangeStatus PeerProtocol::collect(std::int64_t round, TimePoint now, const std::vector<const double*>*& out) {
  next_deadline_ = TimePoint::max();
  if (round != floor_) {
    if (round < floor_)
      throw core::InvalidArgument("agent " + std::to_string(self_.agent) + ": collect of round " + std::to_string(round) +
                                  " after round " + std::to_string(floor_));
    floor_ = round;
    buffer_.seek(round);
    wait_since_ = now;
    next_log_ = now + seconds(opt_.log_interval_s);
  }
  if (failure_ == Failure::kNone && buffer_.complete()) {
    out = &buffer_.take();
    if (hello_owed_) flush_hello(now, false);
    if (opt_.lockstep) round_done(now);
    return core::ExchangeStatus::kOk;
  }
  const std::vector<int> missing = buffer_.missing();
  const auto lost = check_lost(missing, now, "neighbour_vectors");
  if (lost != core::ExchangeStatus::kOk) return lost;
  maybe_retransmit(now);
  // Keepalives once the wait is longer than a hello interval: neighbours waiting for us then know
  // that we are alive and waiting, not hung.
  flush_hello(now, now - wait_since_ >= seconds(opt_.hello_interval_s));
  if (now - wait_since_ < seconds(opt_.hello_interval_s)) schedule(wait_since_ + seconds(opt_.hello_interval_s));
  for (int n : missing) {
    Peer& p = *peer(n);
    if (p.incarnation == 0 || !p.alive || p.left) continue;
    // Silence: a live neighbour that sends nothing at all (no vector, no keepalive) while we wait.
    const TimePoint quiet_since = std::max(p.last_heard, wait_since_);
    const TimePoint silent_until = quiet_since + seconds(opt_.silence_timeout_s);
    if (now >= silent_until) {
      runtime::log_error("exchange_timeout", {{"for", "neighbour_vectors"},
                                              {"tag", tag_json(tag_of(round))},
                                              {"missing", missing},
                                              {"silent", n},
                                              {"silent_s", since(quiet_since, now)},
                                              {"waited_s", since(wait_since_, now)}});
      return give_up(core::ExchangeStatus::kTimeout, n, -1, now);
    }
    schedule(silent_until);
    // Re-request: at once when the neighbour is known to have published this round (its vector
    // was lost, or we restarted behind it), else after resend_after_s, doubling.
    if (p.req_round != round) {
      p.req_round = round;
      p.req_sent = false;
      p.backoff_s = opt_.resend_after_s;
      p.next_request = wait_since_ + seconds(opt_.resend_after_s);
    }
    if (!p.req_sent && (p.latest > round || p.position > round)) p.next_request = now;
    if (now >= p.next_request) {
      PeerMessage r;
      r.kind = MessageKind::kResend;
      r.agent = self_.agent;
      r.run_id = self_.run_id;
      r.incarnation = self_.incarnation;
      r.target = n;
      r.round = round;
      r.tag = tag_of(round);
      transport_.send(r);
      ++counters_.resend_requests;
      buffer_.open(n, round + opt_.replay_batch);
      runtime::log_debug("resend_requested", {{"neighbour", n}, {"from", tag_json(r.tag)}});
      p.req_sent = true;
      p.next_request = now + seconds(p.backoff_s);
      p.backoff_s = std::min(p.backoff_s * 2, opt_.resend_after_s * kMaxBackoffFactor);
    }
    schedule(p.next_request);
  }
  maybe_log_waiting("neighbour_vectors", missing, now);
  return core::ExchangeStatus::kPending;
}

core::ExchangeStatus PeerProtocol::finish(TimePoint now) {
  next_deadline_ = TimePoint::max();
  if (phase_ != PeerPhase::kFinished) {
    phase_ = PeerPhase::kFinished;
    wait_since_ = now;
    next_log_ = now + seconds(opt_.log_interval_s);
    hello_owed_ = true;
  }
  std::vector<int> waiting;
  for (auto& p : peers_) {
    // Finished, and it knows we are (or it is gone: a finished neighbour needs nothing from us).
    const bool done = p.phase == PeerPhase::kFinished && (p.saw_our_finish || p.left || !p.alive);
    if (done) continue;
    // Resumed as finished after a restart: a neighbour never heard since may have finished and
    // left before we came back. After the rejoin timeout we stop waiting for it.
    if (p.incarnation == 0 && resume_ >= schedule_.rounds() && now - started_at_ >= seconds(opt_.rejoin_timeout_s)) {
      runtime::log_warn("end_unconfirmed", {{"neighbour", p.agent},
                                            {"detail", "not heard since this agent restarted with every round done: "
                                                       "it finished and left, or is lost"},
                                            {"waited_s", since(started_at_, now)}});
      p.phase = PeerPhase::kFinished;
      p.saw_our_finish = true;
      continue;
    }
    if (p.incarnation == 0 && resume_ >= schedule_.rounds()) schedule(started_at_ + seconds(opt_.rejoin_timeout_s));
    waiting.push_back(p.agent);
  }
  if (waiting.empty()) {
    // The last news we have (e.g. that a neighbour finished) goes out before we leave.
    if (hello_owed_) send_hello(now);
    next_deadline_ = TimePoint::max();
    return core::ExchangeStatus::kOk;
  }
  std::vector<int> unfinished;
  for (int n : waiting)
    if (peer(n)->phase != PeerPhase::kFinished) unfinished.push_back(n);
  const auto lost = check_lost(unfinished, now, "neighbours_finished");
  if (lost != core::ExchangeStatus::kOk) return lost;
  // Lockstep: an unfinished neighbour may still miss our last vectors (the last round has no next
  // round whose vector would acknowledge it). Its hello saying "finished" ends the re-sends.
  if (!unfinished.empty()) maybe_retransmit(now);
  for (int n : unfinished) {
    const Peer& p = *peer(n);
    if (p.incarnation == 0 || !p.alive || p.left) continue;
    const TimePoint quiet_since = std::max(p.last_heard, wait_since_);
    const TimePoint silent_until = quiet_since + seconds(opt_.silence_timeout_s);
    if (now >= silent_until) {
      runtime::log_error("exchange_timeout", {{"for", "neighbours_finished"}, {"silent", n}, {"silent_s", since(quiet_since, now)}});
      return give_up(core::ExchangeStatus::kTimeout, n, -1, now);
    }
    schedule(silent_until);
  }
  // Finished neighbours that have not confirmed our finish: re-announce; give up after end_timeout_s.
  flush_hello(now, true);
  for (int n : waiting) {
    const Peer& p = *peer(n);
    if (p.phase != PeerPhase::kFinished) continue;
    const TimePoint until = std::max(wait_since_, p.last_heard) + seconds(opt_.end_timeout_s);
    if (now >= until) {
      runtime::log_error("ack_timeout", {{"for", "finish_confirmation"}, {"neighbour", n}, {"waited_s", since(wait_since_, now)}});
      lost_agent_ = n;
      return core::ExchangeStatus::kTimeout;
    }
    schedule(until);
  }
  maybe_log_waiting("neighbours_finished", waiting, now);
  return core::ExchangeStatus::kPending;
}

// ---- lockstep retransmission ----------------------------------------------------------------

double PeerProtocol::retransmit_timeout_s() const {
  if (round_samples_.empty()) return std::min(opt_.retransmit_initial_s, opt_.retransmit_max_s);
  const auto [shortest, longest] = std::minmax_element(round_samples_.begin(), round_samples_.end());
  // Never more than twice the longest recent round: a factor raised by slow rounds that have
  // left the window (or by a burst of short ones) must not keep a later loss waiting.
  const double t = std::min(retransmit_factor_ * *shortest, 2.0 * *longest);
  // dds.resend_after_s (the maximum) may be set below the floor: it wins.
  const double lo = std::min(repairing_ ? opt_.retransmit_min_s : opt_.retransmit_quiet_min_s, opt_.retransmit_max_s);
  return std::clamp(t, lo, opt_.retransmit_max_s);
}

void PeerProtocol::round_done(TimePoint now) {
  // The shortest recent round. A round that a neighbour's re-sent vector completed may be a
  // catch-up round (too short): not measured.
  const bool repaired = floor_ >= 0 && floor_ <= repeated_upto_;
  // The timeout's factor (ProtocolOptions::retransmit_factor_max). A round that a re-sent vector
  // completed saw a loss: re-send sooner. A round whose timer fired but whose vectors all came
  // as first copies lost nothing on its way to us: it was slow (or the neighbour lacked our
  // vector, which the re-send repaired; a loss, but its share is small next to the halving).
  // Neighbours' re-sends of vectors we hold are no sign of loss here: on a CPU-bound host they
  // come from their own slow rounds, and counting them kept every factor at 2 (measured, K=30).
  if (repaired) {
    retransmit_factor_ = std::max(opt_.retransmit_factor, retransmit_factor_ / 2);
    note_repair(now);
  } else if (fired_) {
    ++counters_.unrepaired_timeouts;
    retransmit_factor_ = std::min(opt_.retransmit_factor_max, retransmit_factor_ * 1.25);
  }
  fired_ = false;
  if (repairing_ && now - last_repair_ >= seconds(opt_.retransmit_quiet_after_s)) repairing_ = false;
  if (have_round_done_ && !repaired) {
    const double sample = since(last_round_done_, now);
    if (round_samples_.size() < kRoundWindow) {
      round_samples_.push_back(sample);
    } else {
      round_samples_[round_next_] = sample;
    }
    round_next_ = (round_next_ + 1) % kRoundWindow;
  }
  have_round_done_ = true;
  last_round_done_ = now;
}

void PeerProtocol::maybe_retransmit(TimePoint now) {
  if (!opt_.lockstep || sent_.empty()) return;
  // One timer per wait: a round being collected, or the end barrier (rounds() is no round).
  const std::int64_t wait = phase_ == PeerPhase::kFinished ? schedule_.rounds() : floor_;
  if (wait != retransmit_round_) {
    retransmit_round_ = wait;
    retransmit_interval_s_ = retransmit_timeout_s();
    next_retransmit_ = wait_since_ + seconds(retransmit_interval_s_);
  }
  if (now >= next_retransmit_) {
    // No neighbour is more than one round behind or ahead of us, so a neighbour that still waits
    // for something of ours waits for one of our last two vectors (an older gap is a rejoin: the
    // neighbour asks for it with a re-request).
    const std::int64_t from = std::max(sent_first_, sent_end() - 2);
    counters_.retransmitted += resend(from, sent_end());
    ++counters_.retransmit_timeouts;
    fired_ = true;
    runtime::log_debug("retransmitted", {{"from", tag_json(tag_of(from))},
                                         {"rounds", sent_end() - from},
                                         {"waited_s", since(wait_since_, now)},
                                         {"timeout_s", retransmit_interval_s_},
                                         {"factor", retransmit_factor_}});
    retransmit_interval_s_ = std::min(retransmit_interval_s_ * 2, opt_.retransmit_max_s);
    next_retransmit_ = now + seconds(retransmit_interval_s_);
  }
  schedule(next_retransmit_);
}

void PeerProtocol::abandon(int cause, TimePoint now) {
  if (phase_ == PeerPhase::kFailed) return;
  lost_agent_ = cause;
  phase_ = PeerPhase::kFailed;
  send_hello(now);
}

// ---- checkpoints ----------------------------------------------------------------------------

PeerProtocol::State PeerProtocol::save() const {
  State s;
  save(s);
  return s;
}

namespace {
/// `to` = `from`, in `to`'s own storage (assign keeps its capacity).
void copy_into(std::vector<double>& to, const std::vector<double>* from) {
  if (from == nullptr)
    to.clear();
  else
    to.assign(from->begin(), from->end());
}
}  // namespace

void PeerProtocol::save(State& s) const {
  s.sent_first = sent_first_;
  s.sent.resize(sent_.size());
  std::size_t i = 0;
  for (const auto& v : sent_) copy_into(s.sent[i++], &v);
  const std::int64_t next = floor_ + 1;  // between rounds: floor_ was collected
  s.received.resize(neighbours_.size());
  for (std::size_t k = 0; k < neighbours_.size(); ++k) {
    State::Lane& lane = s.received[k];
    lane.agent = neighbours_[k];
    lane.first = std::max<std::int64_t>(0, next - opt_.retention);
    lane.rounds.resize(static_cast<std::size_t>(std::max<std::int64_t>(0, next - lane.first)));
    for (std::int64_t r = lane.first; r < next; ++r)
      copy_into(lane.rounds[static_cast<std::size_t>(r - lane.first)], buffer_.find(lane.agent, r));
  }
}

void PeerProtocol::restore(State s) {
  core::ensure(!started_, "agent " + std::to_string(self_.agent) + ": restore() after start()");
  for (const auto& v : s.sent)
    core::ensure(v.size() == static_cast<std::size_t>(dim_), "agent " + std::to_string(self_.agent) +
                                                                 ": saved exchange state has vectors of the wrong length");
  // The state comes back from a file: its rounds must be rounds of this schedule, as save() wrote
  // them, so that start() can add their counts to them (sent_first + sent.size(), first + i)
  // without overflowing.
  const std::int64_t rounds = schedule_.rounds();
  const auto in_schedule = [rounds](std::int64_t first, std::size_t count) {
    return first >= 0 && first <= rounds && count <= static_cast<std::uint64_t>(rounds - first);
  };
  bool ok = in_schedule(s.sent_first, s.sent.size());
  for (const auto& lane : s.received) ok = ok && in_schedule(lane.first, lane.rounds.size());
  core::ensure(ok, "agent " + std::to_string(self_.agent) +
                       ": saved exchange state names rounds outside the schedule's 0.." + std::to_string(rounds));
  restored_ = std::move(s);
  have_restored_ = true;
}

}  // namespace fdpe::net
