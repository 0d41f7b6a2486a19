#include "sim_app.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "fdpe/core/errors.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/report/value_file.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

namespace fdpe::services {

namespace {

/// Progress: a redrawn status line on a terminal, else a JSON log line every 5% of the epochs.
class ProgressObserver final : public sim::Observer {
 public:
  explicit ProgressObserver(bool enabled) : tty_(enabled && isatty(STDERR_FILENO)), enabled_(enabled) {}
  void on_run_start(const config::RunConfig& run, std::int64_t epochs) override {
    epochs_ = epochs;
    every_ = std::max<std::int64_t>(1, epochs / 20);
    runtime::log_info("run_start", {{"algorithm", run.name}, {"epochs", epochs}});
  }
  void on_epoch(const config::RunConfig& run, const problem::EpochMetrics& m) override {
    if (!enabled_) return;
    const auto now = std::chrono::steady_clock::now();
    if (tty_) {
      if (m.epoch != epochs_ && now - last_ < std::chrono::milliseconds(100)) return;
      last_ = now;
      std::fprintf(stderr, "\r\033[K[%s] epoch %lld/%lld  sq_emp_error %.3e  sq_error %.3e  disagreement %.3e",
                   run.name.c_str(), static_cast<long long>(m.epoch), static_cast<long long>(epochs_),
                   m.sq_emp_error, m.sq_error, m.disagreement);
      std::fflush(stderr);
    } else if (m.epoch % every_ == 0 || m.epoch == epochs_) {
      runtime::log_info("epoch", {{"algorithm", run.name},
                                  {"epoch", m.epoch},
                                  {"sq_emp_error", m.sq_emp_error},
                                  {"sq_error", m.sq_error},
                                  {"disagreement", m.disagreement}});
    }
  }
  void on_run_end(const problem::RunResult& r) override {
    if (tty_ && enabled_) std::fprintf(stderr, "\n");
    nlohmann::json f = {{"algorithm", r.name},
                        {"epochs", r.curve.empty() ? 0 : r.curve.back().epoch},
                        {"seconds", r.seconds},
                        {"diverged", r.diverged}};
    if (!r.curve.empty()) f["sq_emp_error"] = r.curve.back().sq_emp_error;
    if (r.diverged) {
      f["error"] = r.error;
      runtime::log_error("run_diverged", f);
    } else {
      runtime::log_info("run_end", f);
    }
  }

 private:
  bool tty_, enabled_;
  std::int64_t epochs_ = 0, every_ = 1;
  std::chrono::steady_clock::time_point last_{};
};

/// The scenario line, and a warning when some agents' importance weights collapsed.
void log_scenario(const config::Config& cfg, const problem::Scenario& sc) {
  runtime::log_info("scenario", {{"config", cfg.source},
                                 {"agents", sc.K()},
                                 {"edges", sc.net.graph.edges().size()},
                                 {"samples", sc.agents.front().data->size()},
                                 {"condition_number", sc.conditioning.condition_number()},
                                 {"iterations_per_epoch", sc.J()},
                                 {"theta_o", std::vector<double>(sc.theta_o.data(), sc.theta_o.data() + sc.theta_o.size())},
                                 {"theta_emp", std::vector<double>(sc.empirical.theta.data(),
                                                                   sc.empirical.theta.data() + sc.empirical.theta.size())}});
  int collapsed = 0;
  for (const auto& a : sc.agents) collapsed += a.importance.collapsed ? 1 : 0;
  if (collapsed > 0)
    runtime::log_warn("importance_collapse", {{"agents", collapsed},
                                              {"ess_warn_fraction", cfg.scenario.ess_warn_fraction},
                                              {"hint", cfg.scenario.kind == config::ScenarioKind::kAuvLqr
                                                           ? "exact importance weights are degenerate here; "
                                                             "scenario.importance: on_policy is the documented default"
                                                           : "the behaviour policies are far from the target policy; "
                                                             "narrow scenario.mdp.behaviour_min..behaviour_max"}});
}

/// Every configured run over the in-process network, in order, until a stop. Sets *diverged when
/// one diverged, *stopped when a stop was requested.
std::vector<problem::RunResult> run_network(const config::Config& cfg, const problem::Scenario& sc,
                                            sim::Observer* progress, const core::StopSource& stop, bool* diverged,
                                            bool* stopped) {
  std::vector<problem::RunResult> results;
  for (std::size_t i = 0; i < cfg.algorithm.runs.size() && !*stopped; ++i) {
    results.push_back(sim::run_simulation(sc, cfg, cfg.algorithm.runs[i], static_cast<std::uint32_t>(i), progress,
                                          stop.token()));
    *diverged = *diverged || results.back().diverged;
    *stopped = stop.stop_requested();
  }
  return results;
}

/// Each agent alone (output.alone): the first Fast Diffusion run again, on one agent's data.
report::AloneComparison run_each_alone(const config::Config& cfg, const problem::Scenario& sc,
                                       const std::vector<problem::RunResult>& results, const core::StopSource& stop,
                                       bool* stopped) {
  report::AloneComparison alone;
  for (std::size_t i = 0; i < results.size() && cfg.output.alone && !*stopped; ++i) {
    if (cfg.algorithm.runs[i].kind != core::AlgorithmKind::kFastDiffusion) continue;
    alone.network = &results[i];
    alone.against_theta_o = sc.has_theta_o();
    for (int k = 0; k < sc.K() && !*stopped; ++k) {
      double scale = 1.0;
      alone.alone.push_back(sim::run_alone(sc, cfg, cfg.algorithm.runs[i], k, stop.token(), &scale));
      alone.step_scale.push_back(scale);
      *stopped = stop.stop_requested();
    }
    break;
  }
  if (cfg.output.alone && alone.network == nullptr)
    runtime::log_warn("alone_skipped", {{"reason", "output.alone needs a fast_diffusion run"}});
  return alone;
}

/// The results folder (report::write_results), with the alone rows in summary.json and, for
/// logged data, value.json. Returns the files written; *alone_rows: the rows, when every agent
/// ran alone.
std::vector<std::filesystem::path> write_results_folder(const config::Config& cfg, const problem::Scenario& sc,
                                                        const std::vector<problem::RunResult>& results,
                                                        const report::AloneComparison& alone, bool stopped,
                                                        std::vector<report::AloneRow>* alone_rows,
                                                        std::string* plot_error) {
  auto ctx = report::make_report_context(cfg, sc);
  if (alone.network != nullptr && !stopped) {
    *alone_rows = report::alone_rows(sc, cfg, alone);
    ctx.extra["alone"] = report::alone_json(*alone_rows);
  }
  auto files = report::write_results(cfg.output.dir, ctx, results, plot_error);
  if (cfg.scenario.kind == config::ScenarioKind::kDataset) {
    // The answer as a value function anyone can evaluate (fdpe-value, docs/outputs.md).
    const auto path = std::filesystem::path(cfg.output.dir) / "value.json";
    report::write_value_file(path, report::network_value_function(cfg, results));
    files.push_back(path);
  }
  if (!plot_error->empty()) runtime::log_warn("plot_failed", {{"error", *plot_error}});
  return files;
}

/// alone.csv, alone_theta.csv and the alone figure.
void write_alone_files(const config::Config& cfg, const report::AloneComparison& alone,
                       const std::vector<report::AloneRow>& alone_rows) {
  report::write_alone_csv(std::filesystem::path(cfg.output.dir) / "alone.csv", alone_rows);
  // Each agent's own answer (its theta alone), as final_theta.csv holds the network's.
  problem::RunResult lone;
  lone.name = alone.network->name + " alone";
  for (const auto& a : alone.alone)
    if (!a.final_theta.empty()) lone.final_theta.push_back(a.final_theta.front());
  report::write_final_thetas_csv(std::filesystem::path(cfg.output.dir) / "alone_theta.csv", {lone});
  std::string alone_error;
  if (cfg.output.plot &&
      !report::plot_alone(cfg.output.dir, alone,
                          cfg.swarm.run_id + ": the network against each agent alone (" + alone.network->name + ")",
                          &alone_error))
    runtime::log_warn("plot_failed", {{"error", alone_error}});
}

/// The summary on stdout: the scenario, then each run's final errors.
void print_runs(const config::Config& cfg, const problem::Scenario& sc,
                const std::vector<problem::RunResult>& results) {
  int n_min = sc.agents.front().data->size(), n_max = n_min;
  for (const auto& a : sc.agents) n_min = std::min(n_min, a.data->size()), n_max = std::max(n_max, a.data->size());
  const std::string n_text = n_min == n_max ? std::to_string(n_min) : std::to_string(n_min) + ".." + std::to_string(n_max);
  std::printf("FDPE simulator: K=%d agents, N=%s samples, J=%d iterations/epoch, %zu edges (%s)\n", sc.K(),
              n_text.c_str(), sc.J(), sc.net.graph.edges().size(), cfg.source.c_str());
  if (sc.has_theta_o())
    std::printf("  ||theta_emp - theta_o||^2 = %.3e\n", (sc.empirical.theta - sc.theta_o).squaredNorm());
  else
    std::printf("  no theta_o (logged data: the true value is unknown); theta_emp from every agent's file, condition "
                "number %.3e\n",
                sc.conditioning.condition_number());
  std::printf("  %-16s %8s %14s %14s %14s %9s\n", "algorithm", "epochs", "sq_emp_error", "sq_error", "disagreement",
              "seconds");
  for (const auto& r : results) {
    const auto& m = r.curve.back();
    std::printf("  %-16s %8lld %14.4e %14.4e %14.4e %9.2f%s\n", r.name.c_str(), static_cast<long long>(m.epoch),
                m.sq_emp_error, m.sq_error, m.disagreement, r.seconds, r.diverged ? "  DIVERGED" : "");
    if (r.diverged) std::printf("    %s\n", r.error.c_str());
  }
}

/// The summary's table of each agent alone.
void print_alone(const config::Config& cfg, const problem::Scenario& sc, const report::AloneComparison& alone,
                 const std::vector<report::AloneRow>& alone_rows) {
  std::printf("  each agent alone (%s on its own data, %lld epochs), against theta_o%s:\n", alone.network->name.c_str(),
              static_cast<long long>(cfg.algorithm.epochs),
              sc.has_theta_o() ? "" : " (none for logged data: alone_theta.csv holds each agent's own theta)");
  std::printf("  %5s %8s %9s %7s %10s %10s %12s %14s %11s %14s %14s\n", "agent", "states", "features", "rank C",
              "cond C", "cond A", "own problem", "own solution", "step scale", "alone sq_error", "network's");
  for (const auto& r : alone_rows) {
    const auto& c = r.conditioning;
    std::printf("  %5d %8d %9d %4d/%-2lld %10.2e %10.2e %12s %14.4e %11.3f %14.4e %14.4e%s\n", r.agent, r.states_seen,
                r.features_seen, c.rank_C, static_cast<long long>(sc.problem.theta_prior.size()),
                c.min_eig_C > 0 ? c.max_eig_C / c.min_eig_C : INFINITY, c.min_sv_A > 0 ? c.max_sv_A / c.min_sv_A : INFINITY,
                c.well_posed() ? "well-posed" : "ill-posed", r.own_solution_sq_error, r.step_scale, r.alone_sq_error,
                r.network_sq_error, r.diverged ? "  DIVERGED" : "");
  }
}

}  // namespace

SimApp::SimApp(config::Config cfg, SimOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  if (!opts_.out_dir.empty()) cfg_.output.dir = opts_.out_dir;
  if (opts_.epochs) cfg_.algorithm.epochs = *opts_.epochs;
  if (opts_.progress) cfg_.output.progress = *opts_.progress;
  if (opts_.alone) cfg_.output.alone = true;
  if (!opts_.only.empty()) {
    std::vector<config::RunConfig> kept;
    for (const auto& name : opts_.only) {
      bool found = false;
      for (const auto& r : cfg_.algorithm.runs)
        if (r.name == name) {
          kept.push_back(r);
          found = true;
        }
      if (!found) throw config::ConfigError("--only: no run named '" + name + "' in " + cfg_.source);
    }
    cfg_.algorithm.runs = kept;
  }
  // All K agents live in this process: refuse what this host cannot hold before allocating it.
  const double need = config::estimate_memory(cfg_.swarm.agents, cfg_.scenario.samples(), cfg_.scenario.features()).simulator_bytes;
  const double have = static_cast<double>(::sysconf(_SC_PHYS_PAGES)) * static_cast<double>(::sysconf(_SC_PAGE_SIZE));
  if (have > 0 && need > have)
    throw config::ConfigError(cfg_.source + ": swarm.agents " + std::to_string(cfg_.swarm.agents) + " x scenario.samples " +
                              std::to_string(cfg_.scenario.samples()) + " would need about " +
                              config::format_bytes(need) + " in fdpe-sim, more than this host's " +
                              config::format_bytes(have) + " of memory");
}

int SimApp::run() {
  const auto t0 = std::chrono::steady_clock::now();
  const problem::Scenario sc = problem::build_scenario(cfg_);
  log_scenario(cfg_, sc);
  ProgressObserver progress(cfg_.output.progress);
  bool diverged = false, stopped = false;
  const std::vector<problem::RunResult> results = run_network(cfg_, sc, &progress, stop_, &diverged, &stopped);
  const report::AloneComparison alone = run_each_alone(cfg_, sc, results, stop_, &stopped);
  std::string plot_error;
  std::vector<report::AloneRow> alone_rows;
  const auto files = write_results_folder(cfg_, sc, results, alone, stopped, &alone_rows, &plot_error);
  if (!alone_rows.empty()) write_alone_files(cfg_, alone, alone_rows);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  print_runs(cfg_, sc, results);
  if (!alone_rows.empty()) print_alone(cfg_, sc, alone, alone_rows);
  std::printf("Results in %s/ (%zu files: summary.json, final_theta.csv, curves/, %sdataset/) in %.1f s\n",
              cfg_.output.dir.c_str(), files.size(), plot_error.empty() && cfg_.output.plot ? "figure1.png, " : "",
              secs);
  std::fflush(stdout);
  if (stopped) return runtime::kExitStopped;
  return diverged ? runtime::kExitDiverged : runtime::kExitOk;
}

}  // namespace fdpe::services
