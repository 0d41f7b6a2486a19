#include "swarm_observers.hpp"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "fdpe/core/rng.hpp"
#include "fdpe/runtime/log.hpp"
#include "swarm_app.hpp"

namespace fdpe::services {

namespace {

double seconds_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

Clock::time_point after_seconds(Clock::time_point t, double s) {
  return t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

/// An agent's status state after it has its data (any state after waiting for it). Agents keep a
/// copy in their state directory, so from then on the data generator is no longer needed.
bool has_data(const std::string& state) { return !state.empty() && state != "waiting_data" && state != "no_data"; }

/// How long a data generator's error exit waits for every agent to report its data before it
/// fails the swarm: status samples trail the generator's own view of the confirmations.
constexpr double kDatagenGraceS = 10.0;

constexpr auto kNever = Clock::time_point::max();

}  // namespace

// ---- AgentTracker -------------------------------------------------------------------------------

AgentTracker::AgentTracker(const runtime::Supervisor& sup, const std::vector<ChildId>& agents,
                           dds::StatusSubscriber& statuses, const config::Config& cfg)
    : sup_(sup),
      statuses_(statuses),
      epochs_(cfg.algorithm.epochs),
      total_progress_(static_cast<std::int64_t>(cfg.algorithm.runs.size()) * cfg.algorithm.epochs) {
  for (ChildId id : agents) {
    AgentTrack a;
    a.child = id;
    agents_.push_back(a);
  }
}

int AgentTracker::agent_of(ChildId id) const {
  for (std::size_t k = 0; k < agents_.size(); ++k)
    if (agents_[k].child == id) return static_cast<int>(k);
  return -1;
}

void AgentTracker::recovered(int k, Clock::time_point now, std::int64_t progress, bool at_exit) {
  AgentTrack& a = agents_[static_cast<std::size_t>(k)];
  const double down = seconds_between(*a.died_at, now);
  a.lost_s += down;
  a.recoveries_s.push_back(down);
  nlohmann::json fields = {{"process", sup_.child(a.child).spec.name}, {"down_s", down}, {"progress", progress}};
  if (at_exit) fields["at_exit"] = true;
  runtime::log_info("recovered", fields);
  a.died_at.reset();
  a.progress_at_death = -1;
  if (waiting_recovery == k) waiting_recovery = -1;
}

void AgentTracker::on_exited(ChildId id, const runtime::Supervisor::Child& c, Clock::time_point now) {
  // A restarted agent that finished before the status poll saw its new incarnation (a kill
  // near the end): it recovered, at the latest by now.
  const int k = agent_of(id);
  if (c.code == 0 && k >= 0 && agents_[static_cast<std::size_t>(k)].died_at) recovered(k, now, total_progress_, true);
}

void AgentTracker::on_restarting(ChildId id, const runtime::Supervisor::Child&, Clock::time_point now) {
  const int k = agent_of(id);
  if (k < 0) return;
  AgentTrack& a = agents_[static_cast<std::size_t>(k)];
  a.died_at = a.died_at.value_or(now);
  if (a.progress_at_death < 0) a.progress_at_death = a.progress ? a.progress->first : -1;
  a.dead_incarnation = a.incarnation;
}

// Progress from the status topic: each agent's progress and epoch duration, and recoveries.
void AgentTracker::on_tick(Clock::time_point now) {
  const auto& m = statuses_.latest();
  latest_ = &m;
  const int K = static_cast<int>(agents_.size());
  for (const auto& [k, s] : m) {
    if (k < 0 || k >= K) continue;
    const std::int64_t p = (s.state == "done" || s.state == "finished") ? total_progress_
                                                                       : static_cast<std::int64_t>(s.run) * epochs_ + s.epoch;
    AgentTrack& a = agents_[static_cast<std::size_t>(k)];
    if (!a.progress || a.progress->first != p) {
      // The epoch's duration: the mean since the last change, within one incarnation (not
      // across a kill and its restart, and not only when statuses come one epoch apart: a
      // stale figure would delay the next chaos kill past the end of the session).
      if (a.progress && p > a.progress->first && s.incarnation == a.incarnation)
        a.epoch_s = seconds_between(a.progress->second, now) / static_cast<double>(p - a.progress->first);
      a.progress = std::make_pair(p, now);
    }
    a.incarnation = s.incarnation;
    if (a.died_at && sup_.child(a.child).running && s.incarnation != a.dead_incarnation && p > a.progress_at_death &&
        s.state != "waiting_data")
      recovered(k, now, p, false);
  }
}

// ---- DatagenRule --------------------------------------------------------------------------------

DatagenRule::DatagenRule(runtime::Supervisor& sup, ChildId datagen, AgentTracker& agents)
    : sup_(sup), datagen_(datagen), agents_(agents) {}

// An agent has its data when its status says so, or when it exited 0 (an agent already
// complete, resumed, exits before it publishes any status).
int DatagenRule::agents_with_data() const {
  const auto& m = agents_.subscriber().latest();
  int n = 0;
  const auto& tracks = agents_.agents();
  for (std::size_t k = 0; k < tracks.size(); ++k) {
    const auto& a = sup_.child(tracks[k].child);
    const auto it = m.find(static_cast<int>(k));
    n += (!a.running && a.code == 0) || (it != m.end() && has_data(it->second.state));
  }
  return n;
}

runtime::Supervisor::FailureAction DatagenRule::on_failed(ChildId id, const runtime::Supervisor::Child&,
                                                          bool restartable, Clock::time_point now) {
  // The data generator gave up (for example its wait for confirmations timed out on a loaded
  // host, issue 11) after it had delivered: if every agent has its data, nothing is missing,
  // and a restart would only wait for confirmations again. Their statuses may trail the
  // generator's own view by a moment: then decided in on_tick, within kDatagenGraceS.
  const int K = static_cast<int>(agents_.agents().size());
  if (id == datagen_ && (!restartable || agents_with_data() == K)) {
    failed_at_ = now;
    return runtime::Supervisor::FailureAction::kHold;
  }
  return runtime::Supervisor::FailureAction::kApplyPolicy;
}

void DatagenRule::on_tick(Clock::time_point now) {
  if (failed_at_ && !sup_.failed() && sup_.signals_seen() == 0) judge(seconds_between(*failed_at_, now) > kDatagenGraceS);
}

void DatagenRule::settle() {
  if (failed_at_ && sup_.signals_seen() == 0) judge(true);
}

// Settles a pending generator failure: ignored when every agent has its data, else (once
// `final`) the swarm fails.
void DatagenRule::judge(bool final) {
  const auto& g = sup_.child(datagen_);
  const std::string& log = g.spec.spawn.stdout_path;
  const int K = static_cast<int>(agents_.agents().size());
  const int with = agents_with_data();
  if (with == K) {
    runtime::log_warn("datagen_exit_ignored", {{"process", g.spec.name},
                                               {"exit_code", g.code},
                                               {"reason", "every agent has its data (and keeps a copy in its state directory)"},
                                               {"log", log},
                                               {"last_line", runtime::last_log_line(log)}});
    failed_at_.reset();
    exit_ignored_ = true;
  } else if (final) {
    runtime::log_error("process_failed", {{"process", g.spec.name},
                                          {"exit_code", g.code},
                                          {"restarts", g.restarts},
                                          {"log", log},
                                          {"last_line", runtime::last_log_line(log)},
                                          {"agents_without_data", K - with}});
    failed_at_.reset();
    sup_.fail("process_failed");
  }
}

// ---- ChaosMonkey --------------------------------------------------------------------------------

ChaosPlan make_chaos_plan(const SwarmOptions& o, int K, std::int64_t total_progress) {
  ChaosPlan plan;
  core::Rng rng(o.chaos_seed);
  std::vector<int> pool = o.chaos_agents;
  if (pool.empty())
    for (int k = 0; k < K; ++k) pool.push_back(k);
  for (int i = 0; i < o.chaos_kills; ++i) {
    ChaosPlan::Kill k;
    k.agent = pool[static_cast<std::size_t>(rng.below(pool.size()))];
    // Spread over the session, away from its very start and end.
    k.at_progress = static_cast<std::int64_t>(std::floor((0.1 + 0.75 * rng.uniform01()) * static_cast<double>(total_progress)));
    k.delay_fraction = rng.uniform01();
    plan.kills.push_back(k);
  }
  std::sort(plan.kills.begin(), plan.kills.end(), [](const auto& a, const auto& b) { return a.at_progress < b.at_progress; });
  return plan;
}

ChaosMonkey::ChaosMonkey(runtime::Supervisor& sup, AgentTracker& agents, ChaosPlan plan)
    : sup_(sup), agents_(agents), plan_(std::move(plan)) {}

void ChaosMonkey::on_tick(Clock::time_point now) {
  if (sup_.stopping() || next_kill_ >= plan_.kills.size() || agents_.waiting_recovery >= 0) return;
  const auto& kill = plan_.kills[next_kill_];
  AgentTrack& victim = agents_.agents()[static_cast<std::size_t>(kill.agent)];
  const std::int64_t progress = victim.progress ? victim.progress->first : -1;
  if (kill_at_ == kNever && sup_.child(victim.child).running && victim.progress && progress >= kill.at_progress &&
      progress < agents_.total_progress()) {
    const double epoch = victim.epoch_s.value_or(0.05);
    kill_at_ = after_seconds(now, kill.delay_fraction * epoch);
  }
  if (kill_at_ == kNever || now < kill_at_) return;
  kill_at_ = kNever;
  ++next_kill_;
  if (!sup_.child(victim.child).running) return;
  runtime::log_warn("chaos_kill", {{"process", sup_.child(victim.child).spec.name},
                                   {"kill", next_kill_},
                                   {"of", plan_.kills.size()},
                                   {"progress", progress}});
  victim.died_at = now;
  victim.progress_at_death = progress;
  sup_.signal(victim.child, SIGKILL);
  agents_.waiting_recovery = kill.agent;
}

// ---- ProgressReport -----------------------------------------------------------------------------

ProgressReport::ProgressReport(const runtime::Supervisor& sup, const AgentTracker& agents, const config::Config& cfg,
                               bool progress)
    : sup_(sup),
      agents_(agents),
      cfg_(cfg),
      progress_(progress),
      tty_(progress && isatty(STDOUT_FILENO)),
      last_print_(Clock::now()),
      log_interval_(std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(std::max(10 * cfg.dds.log_interval_s, 10.0)))),
      next_waiting_log_(Clock::now() + log_interval_) {}

void ProgressReport::on_tick(Clock::time_point now) {
  if (now >= next_waiting_log_) {
    next_waiting_log_ = now + log_interval_;
    std::vector<std::string> names;
    for (ChildId id = 0; id < sup_.size(); ++id)
      if (sup_.child(id).running && names.size() < 20) names.push_back(sup_.child(id).spec.name);
    runtime::log_info("waiting", {{"for", "processes"}, {"running", sup_.running_count()}, {"first_running", names}});
  }
  if (progress_ && now - last_print_ > std::chrono::milliseconds(tty_ ? 250 : 2000)) {
    last_print_ = now;
    print_line();
  }
}

void ProgressReport::print_line() {
  const auto& m = agents_.statuses();
  std::int64_t slow_run = std::numeric_limits<std::int64_t>::max(), slow_epoch = 0;
  int slow_agent = -1, reporting = 0, err_n = 0;
  double err = 0.0;
  for (const auto& [k, s] : m) {
    ++reporting;
    const std::int64_t key = static_cast<std::int64_t>(s.run) * (1LL << 40) + s.epoch;
    if (key < slow_run) {
      slow_run = key;
      slow_agent = k;
      slow_epoch = s.epoch;
    }
    if (std::isfinite(s.sq_emp_error)) {
      err += s.sq_emp_error;
      ++err_n;
    }
  }
  std::string run_name = "-";
  if (slow_agent >= 0) {
    const auto r = m.at(slow_agent).run;
    if (r < cfg_.algorithm.runs.size()) run_name = cfg_.algorithm.runs[r].name;
  }
  int restarts = 0;
  for (ChildId id = 0; id < sup_.size(); ++id) restarts += sup_.child(id).restarts;
  char line[320];
  std::snprintf(line, sizeof line,
                "[%s] slowest agent %d at epoch %lld/%lld, mean sq_emp_error %.3e, %d/%d agents reporting, %d "
                "processes running, %d restarts",
                run_name.c_str(), slow_agent, static_cast<long long>(slow_epoch),
                static_cast<long long>(cfg_.algorithm.epochs), err_n ? err / err_n : std::nan(""), reporting,
                cfg_.swarm.agents, sup_.running_count(), restarts);
  if (tty_)
    std::printf("\r\033[K%s", line);
  else
    std::printf("%s\n", line);
  std::fflush(stdout);
}

void ProgressReport::finish() {
  if (tty_) std::printf("\n");
}

}  // namespace fdpe::services
