#include "datagen_app.hpp"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <filesystem>

#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/dds/trajectory.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/notify.hpp"
#include "fdpe/runtime/teardown.hpp"
#include "fdpe/security/security.hpp"
#include "fdpe/problem/scenario.hpp"

namespace fdpe::services {

namespace {
std::vector<double> to_vec(const Eigen::VectorXd& v) { return {v.data(), v.data() + v.size()}; }

/// An agent has confirmed its data once its status is past "waiting_data" (an agent that gave
/// up waiting says "no_data").
bool confirmed(const dds::AgentStatus& s) {
  return !s.state.empty() && s.state != "waiting_data" && s.state != "no_data";
}

/// How many of the K agents have confirmed their data.
int count_confirmed(const dds::StatusSubscriber::StatusMap& m, int K) {
  int n = 0;
  for (const auto& [agent, s] : m) n += (agent >= 0 && agent < K && confirmed(s)) ? 1 : 0;
  return n;
}

/// The scenario line: what this generator serves.
void log_scenario(const config::Config& cfg, const problem::Scenario& sc) {
  runtime::log_info("scenario", {{"config", cfg.source},
                                 {"run_id", cfg.swarm.run_id},
                                 {"agents", sc.K()},
                                 {"samples", sc.raw.front().size()},
                                 {"theta_o", to_vec(sc.theta_o)},
                                 {"theta_emp", to_vec(sc.empirical.theta)}});
}

/// output.export_dataset: <output.dir>/dataset.
void write_dataset_export(const config::Config& cfg, const problem::Scenario& sc) {
  const auto files = report::export_dataset(cfg.output.dir, cfg, sc);
  runtime::log_info("dataset_exported", {{"dir", (std::filesystem::path(cfg.output.dir) / "dataset").string()},
                                         {"files", files.size()}});
}

/// Every agent's trajectories and the references, then READY=1.
void publish(const config::Config& cfg, const problem::Scenario& sc, dds::TrajectoryPublisher& trajectories,
             dds::ReferencePublisher& references) {
  const int K = sc.K();
  for (const auto& raw : sc.raw) trajectories.publish(raw, cfg.swarm.run_id);
  references.publish({cfg.swarm.run_id, to_vec(sc.theta_o), to_vec(sc.empirical.theta), to_vec(sc.empirical.omega)});
  runtime::log_info("published", {{"trajectories", K}, {"reference", true}});
  runtime::notify::ready("published " + std::to_string(K) + " trajectories (run_id " + cfg.swarm.run_id +
                         ", domain " + std::to_string(cfg.dds.domain) + "); waiting for the agents' confirmations");
}

/// Waits for every agent's confirmation. Returns true when all K confirmed, false when stopped or
/// when a wait of dds.datagen_linger_s brought no new confirmation.
bool wait_for_confirmations(const config::DdsConfig& dcfg, dds::StatusSubscriber& statuses, int K,
                            const core::StopSource& stop) {
  // Progress-based: dds.datagen_linger_s bounds the wait for the *next* confirmation, not for all
  // of them. A loaded host with 100 agents (2 cores, 3 iterations/s each) confirms slowly but
  // steadily; only a wait in which nobody new confirms ends it.
  int confirmed_n = count_confirmed(statuses.latest(), K);
  bool ok = confirmed_n == K;
  while (!ok) {
    const int before = confirmed_n;
    const bool moved = statuses.wait_until(
        [&](const dds::StatusSubscriber::StatusMap& m) { return count_confirmed(m, K) > before; },
        dcfg.datagen_linger_s, stop.token(), "agent_confirmations");
    confirmed_n = count_confirmed(statuses.latest(), K);
    ok = confirmed_n == K;
    if (!moved || stop.stop_requested()) break;
    runtime::log_debug("confirmations", {{"confirmed", confirmed_n}, {"agents", K}});
  }
  return ok;
}

/// Every agent confirmed: says so, and lets the reference's readers acknowledge it.
void announce_all_confirmed(const config::DdsConfig& dcfg, dds::ReferencePublisher& references, int K,
                            const core::StopSource& stop) {
  runtime::log_info("all_confirmed", {{"agents", K}});
  runtime::notify::status("all " + std::to_string(K) + " agents confirmed their trajectories");
  // Agents confirm their trajectory; the reference (monitoring only) travels on its own
  // writer. Let every matched reader acknowledge it before this writer goes away.
  if (!references.wait_acknowledged(dcfg.end_timeout_s, stop.token()) && !stop.stop_requested())
    runtime::log_warn("reference_not_acknowledged",
                      {{"matched_readers", references.matched_readers()}, {"waited_s", dcfg.end_timeout_s}});
}

/// Daemon mode: keep the TRANSIENT_LOCAL samples available to restarted agents until stopped.
void serve_until_stopped(const config::DdsConfig& dcfg, dds::TrajectoryPublisher& trajectories,
                         dds::StatusSubscriber& statuses, int K, double keepalive_s, const core::StopSource& stop) {
  // A daemon heartbeat for log-based monitoring: every 10 x dds.log_interval_s (at least 1 s).
  const auto beat = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(std::max(1.0, 10 * dcfg.log_interval_s)));
  auto serving = [&] {
    const int n = count_confirmed(statuses.latest(), K);
    runtime::log_info("serving", {{"until", "SIGTERM"},
                                  {"trajectory_readers", trajectories.matched_readers()},
                                  {"confirmed", n},
                                  {"agents", K}});
    runtime::notify::status("serving " + std::to_string(K) + " trajectories; " + std::to_string(n) + "/" +
                            std::to_string(K) + " agents confirmed");
  };
  serving();
  // Wakes for the log heartbeat and, under a watchdog, for the keepalive.
  const auto tick = keepalive_s > 0 ? std::min(beat, std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                         std::chrono::duration<double>(keepalive_s)))
                                    : beat;
  std::mutex mu;
  std::condition_variable cv;
  const core::StopCallback wake(stop.token(), [&] {
    { std::lock_guard<std::mutex> lk(mu); }
    cv.notify_all();
  });
  auto next_beat = std::chrono::steady_clock::now() + beat;
  std::unique_lock<std::mutex> lk(mu);
  while (!cv.wait_for(lk, tick, [&stop] { return stop.stop_requested(); })) {
    lk.unlock();
    if (keepalive_s > 0) runtime::notify::alive();
    if (std::chrono::steady_clock::now() >= next_beat) {
      serving();
      next_beat += beat;
    }
    lk.lock();
  }
}

/// The timeout line, naming the agents that did not confirm.
void log_missing(const config::DdsConfig& dcfg, dds::StatusSubscriber& statuses, int K) {
  std::vector<int> missing;
  const auto& m = statuses.latest();
  for (int k = 0; k < K; ++k) {
    const auto it = m.find(k);
    if (it == m.end() || !confirmed(it->second)) missing.push_back(k);
  }
  runtime::log_error("timeout", {{"for", "agent_confirmations"},
                                 {"waited_s", dcfg.datagen_linger_s},
                                 {"detail", "no new confirmation within dds.datagen_linger_s"},
                                 {"missing", missing}});
}
}  // namespace

DatagenApp::DatagenApp(config::Config cfg, DatagenOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  // Logged data stays on the robot that logged it: each agent reads its own file, and no process
  // gathers them to serve over the network (docs/datasets.md).
  if (cfg_.scenario.kind == config::ScenarioKind::kDataset)
    throw config::ConfigError(cfg_.source + ": scenario.kind dataset needs no fdpe-datagen: each fdpe-agent reads its own "
                              "log (scenario.dataset.path) on its own host; start the agents alone");
  if (!opts_.results_dir.empty()) cfg_.output.dir = opts_.results_dir;
  config::check_dds_files(cfg_);
}

int DatagenApp::run() {
  const auto& dcfg = cfg_.dds;
  const problem::Scenario sc = problem::build_scenario(cfg_);
  const int K = sc.K();
  log_scenario(cfg_, sc);
  if (cfg_.output.export_dataset) write_dataset_export(cfg_, sc);

  // Bounds the teardown of the DDS entities below (runtime/teardown.hpp); armed on return.
  runtime::TeardownDeadline teardown;
  auto finish = [&teardown](int code) {
    teardown.arm(20.0, code, "fdpe-datagen: deleting its DDS entities");
    return code;
  };
  dds::Participant participant(dcfg, "fdpe-datagen", opts_.participant_id, security::kDatagenIdentity);
  const double keepalive_s = runtime::notify::keepalive_interval_s();
  participant.set_keepalive(keepalive_s, runtime::notify::alive);
  dds::TrajectoryPublisher trajectories(participant, dcfg);
  dds::ReferencePublisher references(participant, dcfg);
  dds::StatusSubscriber statuses(participant, dcfg, cfg_.swarm.run_id);
  publish(cfg_, sc, trajectories, references);

  const bool ok = wait_for_confirmations(dcfg, statuses, K, stop_);
  if (ok) announce_all_confirmed(dcfg, references, K, stop_);
  if (opts_.linger_forever && !stop_.stop_requested()) {
    serve_until_stopped(dcfg, trajectories, statuses, K, keepalive_s, stop_);
    return finish(runtime::kExitOk);  // SIGTERM is how a serving data generator is meant to end
  }
  if (ok) return finish(runtime::kExitOk);
  if (stop_.stop_requested()) return finish(runtime::kExitStopped);
  log_missing(dcfg, statuses, K);
  return finish(runtime::kExitTimeout);
}

}  // namespace fdpe::services
