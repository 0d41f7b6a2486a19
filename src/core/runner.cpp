#include "fdpe/core/runner.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

namespace fdpe::core {


const char* to_string(ExchangeStatus s) {
  switch (s) {
    case ExchangeStatus::kOk: return "ok";
    case ExchangeStatus::kPending: return "pending";
    case ExchangeStatus::kTimeout: return "timeout";
    case ExchangeStatus::kStopped: return "stopped";
    case ExchangeStatus::kPeerLost: return "peer_lost";
    case ExchangeStatus::kFailed: return "failed";
  }
  return "?";
}

const char* to_string(RunnerOutcome o) {
  switch (o) {
    case RunnerOutcome::kRunning: return "running";
    case RunnerOutcome::kCompleted: return "completed";
    case RunnerOutcome::kDiverged: return "diverged";
    case RunnerOutcome::kStopped: return "stopped";
    case RunnerOutcome::kTimeout: return "timeout";
    case RunnerOutcome::kPeerLost: return "peer_lost";
    case RunnerOutcome::kFailed: return "failed";
  }
  return "?";
}

AgentRunner::AgentRunner(int agent, RoundSchedule schedule, Factory factory, NeighbourExchange& exchange,
                         Options options)
    : lockstep_(exchange.lockstep()),
      iterations_(schedule.iterations),
      refuse_non_finite_(options.refuse_non_finite),
      exchange_(&exchange),
      agent_(agent),
      schedule_(schedule),
      factory_(std::move(factory)),
      options_(options) {
  ensure(schedule_.runs >= 1 && schedule_.epochs >= 1 && schedule_.iterations >= 1,
         "agent " + std::to_string(agent) + ": a session needs at least one run, epoch and iteration");
  ensure(options_.checkpoint_every_epochs >= 0, "checkpoint_every_epochs must be >= 0");
  ensure(options_.checkpoint_max_rounds >= 0, "checkpoint_max_rounds must be >= 0");
  ensure(static_cast<bool>(factory_), "agent " + std::to_string(agent) + ": no algorithm factory");
  ensure(schedule_.agreement >= 0, "agent " + std::to_string(agent) + ": negative agreement rounds");
  ensure(schedule_.agreement == 0 || !options_.agreement.empty(),
         "agent " + std::to_string(agent) + ": agreement rounds without an agreement vector");
  ensure(options_.agreement.empty() || static_cast<std::size_t>(options_.agreement_dim) >= options_.agreement.size(),
         "agent " + std::to_string(agent) + ": the agreement vector does not fit the exchange's dimension");
  for (double v : options_.agreement)
    ensure(std::isfinite(v), "agent " + std::to_string(agent) + ": the agreement vector must be finite");
  ensure(std::isfinite(options_.tolerance) && options_.tolerance >= 0.0 && options_.vote_rounds >= 0,
         "agent " + std::to_string(agent) + ": the stopping rule needs a tolerance >= 0 and vote_rounds >= 0");
  voting_ = options_.tolerance > 0.0;
  checkpoint_interval_ =
      checkpoint_interval_rounds(options_.checkpoint_every_epochs, schedule_.iterations, options_.checkpoint_max_rounds);
  agreed_ = options_.agreement;
  // Without rounds to run, the agent's own entries are the agreed ones.
  agreement_done_ = schedule_.agreement == 0;
  if (schedule_.agreement > 0) tag_ = schedule_.tag(0);
}

void AgentRunner::resume(RunnerPosition p) {
  ensure(phase_ == RunnerPhase::kStarting && !stepped_,
         "agent " + std::to_string(agent_) + ": resume() after the first step");
  if (p.run > schedule_.runs || (p.run == schedule_.runs && !p.algorithm.empty()))
    throw StateError("agent " + std::to_string(agent_) + ": saved position names run " + std::to_string(p.run) +
                     " of a session with " + std::to_string(schedule_.runs) + " runs");
  resume_ = std::move(p);
  tag_ = IterationTag{resume_.run, 0, 0};
  if (schedule_.agreement > 0) {
    if (!resume_.agreed.empty()) {
      if (resume_.agreed.size() != options_.agreement.size())
        throw StateError("agent " + std::to_string(agent_) + ": saved position agreed on " +
                         std::to_string(resume_.agreed.size()) + " entries, this session agrees on " +
                         std::to_string(options_.agreement.size()));
      agreed_ = resume_.agreed;
      agreement_done_ = true;
    } else if (resume_.run == 0 && resume_.algorithm.empty()) {
      tag_ = schedule_.tag(0);  // the agreement rounds again, from their first
    } else {
      throw StateError("agent " + std::to_string(agent_) + ": saved position is past the agreement rounds but holds no agreed values");
    }
  }
  if (!resume_.run_epochs.empty()) {
    if (resume_.run_epochs.size() != schedule_.runs)
      throw StateError("agent " + std::to_string(agent_) + ": saved position has the epochs of " +
                       std::to_string(resume_.run_epochs.size()) + " runs, this session " + std::to_string(schedule_.runs));
    for (std::uint32_t r = 0; r < schedule_.runs; ++r) {
      const std::int64_t e = resume_.run_epochs[r];
      if (e < 1 || e > schedule_.epochs)
        throw StateError("agent " + std::to_string(agent_) + ": saved position ends run " + std::to_string(r) + " after " +
                         std::to_string(e) + " epochs, outside 1.." + std::to_string(schedule_.epochs));
      schedule_.end_run_at(r, e);
      if (e < schedule_.epochs) exchange_->end_run_at(r, e);  // the exchange numbers rounds as we do
    }
  }
  if (!resume_.algorithm.empty()) {
    // Restore now, so that tag() (which the start barrier announces) is the saved round.
    build_run(resume_.run, resume_.algorithm);
    resume_.algorithm.clear();
    prebuilt_ = true;
    if (voting_) {
      if (!resume_.vote.prev_theta.empty() && resume_.vote.prev_theta.size() != static_cast<std::size_t>(alg_->dim() / 2))
        throw StateError("agent " + std::to_string(agent_) + ": saved vote has " +
                         std::to_string(resume_.vote.prev_theta.size()) + " entries of theta, this run " +
                         std::to_string(alg_->dim() / 2));
      if (!resume_.vote.prev_theta.empty()) vote_ = resume_.vote;
    }
  }
}

void AgentRunner::build_run(std::uint32_t run, const std::vector<std::uint8_t>& state) {
  alg_ = factory_(run, agreed_);
  algp_ = alg_.get();
  ensure(alg_ != nullptr && alg_->iterations_per_epoch() == schedule_.iterations,
         "agent " + std::to_string(agent_) + ": the algorithm of run " + std::to_string(run) +
             " does not have the schedule's " + std::to_string(schedule_.iterations) + " iterations per epoch");
  resumed_run_ = !state.empty();
  if (resumed_run_) alg_->restore_state(state);
  if (alg_->epoch() >= schedule_.epochs_of(run))
    throw StateError("agent " + std::to_string(agent_) + ": restored state is past the end of run " + std::to_string(run));
  tag_ = IterationTag{run, alg_->epoch(), alg_->iteration()};
  if (voting_) vote_reset();
  plan_checkpoint();
}

// ---- the stopping rule ------------------------------------------------------------------------

namespace {
/// |a - b| / |a| over the first n entries (|a - b| when a = 0).
double relative_distance(const double* a, const double* b, std::size_t n) {
  double d = 0.0, s = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    d += (a[i] - b[i]) * (a[i] - b[i]);
    s += a[i] * a[i];
  }
  return s > 0.0 ? std::sqrt(d) / std::sqrt(s) : std::sqrt(d);
}
}  // namespace

void AgentRunner::vote_reset() {
  vote_ = VoteState{};
  const auto th = alg_->theta();
  vote_.prev_theta.assign(th.data(), th.data() + th.size());
  own_agree_ = 0.0;
  vote_out_.assign(static_cast<std::size_t>(alg_->dim() + kVoteEntries), 0.0);
}

void AgentRunner::vote_send(const std::vector<double>& phi) {
  std::copy(phi.begin(), phi.end(), vote_out_.begin());
  double* entries = vote_out_.data() + phi.size();
  entries[0] = entries[1] = 0.0;
  if (vote_.in_flight) {
    const std::int64_t round = schedule_.index(tag_);
    if (round >= vote_.first_round && round < vote_.first_round + options_.vote_rounds) {
      entries[0] = vote_.change;
      entries[1] = vote_.agree;
    }
  }
  exchange_->publish(tag_, vote_out_);
}

void AgentRunner::vote_receive(const std::vector<const double*>& nbr) {
  const std::size_t n2 = static_cast<std::size_t>(alg_->dim()), M = n2 / 2;
  if (vote_.in_flight) {
    const std::int64_t round = schedule_.index(tag_);
    const std::int64_t last = vote_.first_round + options_.vote_rounds - 1;
    if (round >= vote_.first_round && round <= last) {
      for (const double* v : nbr) {
        vote_.change = std::max(vote_.change, v[n2]);
        vote_.agree = std::max(vote_.agree, v[n2 + 1]);
      }
      if (round == last) {
        last_vote_ = VoteResult{};
        last_vote_.run = tag_.run;
        last_vote_.epoch = schedule_.tag(vote_.first_round).epoch;
        last_vote_.change = vote_.change;
        last_vote_.agree = vote_.agree;
        last_vote_.stop = vote_.change <= options_.tolerance && vote_.agree <= options_.tolerance;
        vote_.in_flight = false;
        if (last_vote_.stop) {
          // The run ends with the epoch in progress: every agent decides at this round.
          last_vote_.stop_epochs = tag_.epoch + 1;
          if (last_vote_.stop_epochs < schedule_.epochs_of(tag_.run)) {
            schedule_.end_run_at(tag_.run, last_vote_.stop_epochs);
            exchange_->end_run_at(tag_.run, last_vote_.stop_epochs);
          }
        }
        notify([this](RunnerObserver& o) { o.on_vote(*this); });
      }
    }
  }
  // The disagreement of the epoch's last round: what the next vote, at this epoch's end, carries.
  if (tag_.iteration + 1 == iterations_) {
    double worst = 0.0;
    for (const double* v : nbr) worst = std::max(worst, relative_distance(vote_out_.data(), v, M));
    own_agree_ = worst;
  }
}

void AgentRunner::vote_start() {
  // Every epoch end: this agent's change over the epoch; a vote starts when none is in flight.
  const auto th = alg_->theta();
  const double change = relative_distance(th.data(), vote_.prev_theta.data(), static_cast<std::size_t>(th.size()));
  vote_.prev_theta.assign(th.data(), th.data() + th.size());
  if (vote_.in_flight || tag_.epoch < 1 || tag_.epoch >= schedule_.epochs_of(tag_.run)) return;
  vote_.in_flight = true;
  vote_.first_round = schedule_.index(tag_);
  vote_.change = change;
  vote_.agree = own_agree_;
  if (options_.vote_rounds > 0) return;
  // A single agent (no rounds to vote in): its own values decide, and the run ends here.
  last_vote_ = VoteResult{tag_.run, tag_.epoch, change, own_agree_, false, 0};
  last_vote_.stop = change <= options_.tolerance && own_agree_ <= options_.tolerance;
  vote_.in_flight = false;
  if (last_vote_.stop) {
    last_vote_.stop_epochs = tag_.epoch;
    schedule_.end_run_at(tag_.run, tag_.epoch);
    exchange_->end_run_at(tag_.run, tag_.epoch);
  }
  notify([this](RunnerObserver& o) { o.on_vote(*this); });
}

std::int64_t checkpoint_interval_rounds(std::int64_t every_epochs, std::int32_t J, std::int64_t max_rounds) {
  ensure(every_epochs >= 0 && J >= 1 && max_rounds >= 0, "checkpoint interval: negative epochs or rounds");
  if (every_epochs == 0) return max_rounds;
  // every_epochs * J, without overflowing: a cap, when there is one, is the smaller.
  const std::int64_t cap = max_rounds > 0 ? max_rounds : INT64_MAX;
  return every_epochs > cap / J ? cap : std::min(cap, every_epochs * J);
}

void AgentRunner::plan_checkpoint() {
  next_checkpoint_ = iterations_;  // none inside this epoch
  const std::int64_t c = checkpoint_interval_;
  if (c <= 0 || c % iterations_ == 0) return;  // whole epochs: end_epoch's
  // Rounds of the run are numbered epoch * J + iteration; one is due at every multiple of c.
  const std::int64_t start = tag_.epoch * iterations_;
  const std::int64_t next = ((start + tag_.iteration) / c + 1) * c;
  if (next - start < iterations_) next_checkpoint_ = static_cast<std::int32_t>(next - start);
}

RunnerOutcome AgentRunner::checkpoint_inside_epoch() {
  notify([this](RunnerObserver& o) { o.on_checkpoint_due(*this); });
  plan_checkpoint();
  return RunnerOutcome::kRunning;
}

RunnerPosition AgentRunner::position() const {
  ensure(phase_ != RunnerPhase::kReceive && phase_ != RunnerPhase::kAgreeReceive,
         "agent " + std::to_string(agent_) + ": position() in the middle of a round");
  if (phase_ == RunnerPhase::kStarting) return resume_;
  RunnerPosition p;
  if (phase_ == RunnerPhase::kAgreeSend) return p;  // run 0, not started: the rounds again
  p.run = tag_.run;
  if (schedule_.agreement > 0 && agreement_done_) p.agreed = agreed_;  // never a partial minimum
  p.run_epochs = schedule_.run_epochs;
  if (between_runs_ || phase_ == RunnerPhase::kFinishing || phase_ == RunnerPhase::kDone || alg_ == nullptr) return p;
  p.algorithm = alg_->save_state();
  if (voting_) p.vote = vote_;
  return p;
}

RunnerOutcome AgentRunner::run(const StopToken& stop) {
  for (;;) {
    if (stop.stop_requested() && phase_ != RunnerPhase::kDone) return fail(ExchangeStatus::kStopped);
    const RunnerOutcome o = step();
    if (o != RunnerOutcome::kRunning) return o;
    if (pending_) throw InvalidArgument("agent " + std::to_string(agent_) + ": AgentRunner::run() needs a blocking exchange");
  }
}

std::int64_t AgentRunner::rounds_done() const {
  if (first_round_ < 0) return 0;
  const std::int64_t now = tag_.run >= schedule_.runs ? schedule_.rounds() : schedule_.index(tag_);
  return now - first_round_;
}

RunnerOutcome AgentRunner::step() {
  pending_ = false;
  switch (phase_) {
    case RunnerPhase::kStarting: return start_barrier();
    case RunnerPhase::kAgreeSend: return agree_send();
    case RunnerPhase::kAgreeReceive: return agree_receive();
    case RunnerPhase::kSend: return send();
    case RunnerPhase::kReceive: return receive();
    case RunnerPhase::kFinishing: return finish_barrier();
    case RunnerPhase::kDone: break;
  }
  return outcome_;
}

RunnerOutcome AgentRunner::start_barrier() {
  stepped_ = true;  // the exchange now knows the resume round: resume() may not change it
  const ExchangeStatus s = exchange_->start(tag_);
  pending_ = s == ExchangeStatus::kPending;
  if (pending_) return RunnerOutcome::kRunning;
  if (s != ExchangeStatus::kOk) return fail(s);
  notify([this](RunnerObserver& o) { o.on_start(*this); });
  if (resume_.run == schedule_.runs) {
    first_round_ = schedule_.rounds();
    phase_ = RunnerPhase::kFinishing;
  } else if (!agreement_done_) {
    first_round_ = 0;
    agree_out_.assign(static_cast<std::size_t>(options_.agreement_dim), 0.0);
    phase_ = RunnerPhase::kAgreeSend;
  } else {
    begin_run();
  }
  resume_ = RunnerPosition{};
  return outcome_;
}

RunnerOutcome AgentRunner::agree_send() {
  std::copy(agreed_.begin(), agreed_.end(), agree_out_.begin());
  exchange_->publish(tag_, agree_out_);
  phase_ = RunnerPhase::kAgreeReceive;
  return RunnerOutcome::kRunning;
}

RunnerOutcome AgentRunner::agree_receive() {
  const std::vector<const double*>* nbr = nullptr;
  const ExchangeStatus s = exchange_->collect(tag_, nbr);
  if (s != ExchangeStatus::kOk) return not_collected(s);
  for (const double* v : *nbr)
    for (std::size_t i = 0; i < agreed_.size(); ++i) agreed_[i] = std::min(agreed_[i], v[i]);
  if (++tag_.iteration < schedule_.agreement) {
    phase_ = RunnerPhase::kAgreeSend;
    return RunnerOutcome::kRunning;
  }
  agreement_done_ = true;
  tag_ = IterationTag{0, 0, 0};
  begin_run();
  return outcome_;
}

void AgentRunner::begin_run() {
  if (!prebuilt_) build_run(tag_.run, {});
  prebuilt_ = false;
  if (first_round_ < 0) first_round_ = schedule_.index(tag_);
  phase_ = RunnerPhase::kSend;
  notify([this](RunnerObserver& o) { o.on_run_start(*this); });
}

void AgentRunner::out_of_turn(const char* what) const {
  throw InvalidArgument("agent " + std::to_string(agent_) + ": " + what + " out of turn");
}

RunnerOutcome AgentRunner::refuse_non_finite() {
  return diverged(DivergenceError(agent_, tag_.epoch, INFINITY, to_string(alg_->kind())));
}

RunnerOutcome AgentRunner::not_collected(ExchangeStatus s) {
  pending_ = s == ExchangeStatus::kPending;
  return pending_ ? RunnerOutcome::kRunning : fail(s);
}

RunnerOutcome AgentRunner::combine_diverged(const DivergenceError& e) { return diverged(e); }

std::size_t AgentRunner::lockstep_epoch(AgentRunner* rs, std::size_t n) {
  if (n == 0) return 0;
  const IterationTag at = rs[0].tag_;
  bool batch = true;
  for (std::size_t k = 0; k < n && batch; ++k) {
    const AgentRunner& r = rs[k];
    batch = r.phase_ == RunnerPhase::kSend && r.lockstep_.list != nullptr && r.lockstep_.slot != nullptr &&
            !r.refuse_non_finite_ && !r.voting_ && r.next_checkpoint_ >= r.iterations_ && r.tag_.run == at.run && r.tag_.epoch == at.epoch &&
            r.tag_.iteration == at.iteration && r.iterations_ == rs[0].iterations_;
  }
  ensure(batch, "lockstep_epoch: every runner must be about to send the same round, over a lockstep exchange, "
                "without refuse_non_finite, the stopping rule or a checkpoint inside the epoch");
  struct Hot {
    AgentAlgorithm* alg;
    const double* const* slot;
    const std::vector<const double*>* list;
  };
  std::vector<Hot> hot(n);
  for (std::size_t k = 0; k < n; ++k) hot[k] = {rs[k].algp_, rs[k].lockstep_.slot, rs[k].lockstep_.list};
  const std::int32_t J = rs[0].iterations_;
  for (std::int32_t i = at.iteration; i < J; ++i) {
    for (std::size_t k = 0; k < n; ++k) {
      const std::vector<double>& phi = hot[k].alg->local_step();
      if (*hot[k].slot != phi.data()) {  // the buffer moved (in practice: never after the first round)
        rs[k].tag_.iteration = i;
        rs[k].exchange_->publish(rs[k].tag_, phi);
      }
    }
    for (std::size_t k = 0; k < n; ++k) {
      try {
        hot[k].alg->combine(*hot[k].list);
      } catch (const DivergenceError& e) {
        // Where the one-by-one loop would leave them: before k, round i done; k diverged; after
        // k, round i sent and not received.
        for (std::size_t j = 0; j < n; ++j) {
          rs[j].tag_.iteration = j < k ? i + 1 : i;
          rs[j].phase_ = j < k ? RunnerPhase::kSend : RunnerPhase::kReceive;
        }
        if (i + 1 == J)  // the ones before k completed the epoch
          for (std::size_t j = 0; j < k; ++j) rs[j].end_epoch();
        rs[k].combine_diverged(e);
        return k;
      }
    }
  }
  for (std::size_t k = 0; k < n; ++k) {
    rs[k].tag_.iteration = J;
    rs[k].end_epoch();
  }
  return n;
}

RunnerOutcome AgentRunner::end_epoch() {
  tag_.iteration = 0;
  ++tag_.epoch;
  notify([this](RunnerObserver& o) { o.on_epoch_end(*this); });
  if (voting_) vote_start();  // before the checkpoint below, which then holds the vote
  if (tag_.epoch == schedule_.epochs_of(tag_.run)) return end_run();
  if (checkpoint_interval_ > 0 && tag_.epoch * iterations_ % checkpoint_interval_ == 0)
    notify([this](RunnerObserver& o) { o.on_checkpoint_due(*this); });
  plan_checkpoint();
  return RunnerOutcome::kRunning;
}

RunnerOutcome AgentRunner::end_run() {
  notify([this](RunnerObserver& o) { o.on_run_end(*this); });
  tag_ = IterationTag{tag_.run + 1, 0, 0};
  resumed_run_ = false;
  // A run boundary: position() is "run r+1, not started" while the observers persist it; the
  // finished run's algorithm stays readable until the next one is built.
  between_runs_ = true;
  notify([this](RunnerObserver& o) { o.on_checkpoint_due(*this); });
  between_runs_ = false;
  if (tag_.run == schedule_.runs) {
    phase_ = RunnerPhase::kFinishing;  // the last algorithm stays readable
  } else {
    begin_run();
  }
  return RunnerOutcome::kRunning;
}

RunnerOutcome AgentRunner::finish_barrier() {
  const ExchangeStatus s = exchange_->finish();
  pending_ = s == ExchangeStatus::kPending;
  if (pending_) return RunnerOutcome::kRunning;
  if (s != ExchangeStatus::kOk) return fail(s);
  phase_ = RunnerPhase::kDone;
  outcome_ = RunnerOutcome::kCompleted;
  notify([this](RunnerObserver& o) { o.on_finish(*this); });
  return outcome_;
}

RunnerOutcome AgentRunner::fail(ExchangeStatus s) {
  pending_ = false;
  exchange_status_ = s;
  phase_ = RunnerPhase::kDone;
  switch (s) {
    case ExchangeStatus::kStopped: outcome_ = RunnerOutcome::kStopped; break;
    case ExchangeStatus::kTimeout: outcome_ = RunnerOutcome::kTimeout; break;
    case ExchangeStatus::kPeerLost: outcome_ = RunnerOutcome::kPeerLost; break;
    default: outcome_ = RunnerOutcome::kFailed; break;
  }
  return outcome_;
}

RunnerOutcome AgentRunner::diverged(const DivergenceError& e) {
  divergence_ = e;
  exchange_->abandon();
  phase_ = RunnerPhase::kDone;
  outcome_ = RunnerOutcome::kDiverged;
  notify([this](RunnerObserver& o) { o.on_run_end(*this); });
  return outcome_;
}

}  // namespace fdpe::core
