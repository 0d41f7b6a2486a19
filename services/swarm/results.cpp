#include "results.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "fdpe/problem/dataset.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/report/value_file.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/sim/simulator.hpp"

namespace fdpe::services {

namespace {

namespace fs = std::filesystem;

using AgentFiles = std::vector<std::optional<report::AgentResults>>;  ///< [k]: agent k's, if read

/// The runs that some agent recorded, as the simulator's results model holds them.
struct Runs {
  std::vector<problem::RunResult> results;
  std::vector<std::size_t> configured;  ///< results[i] is configured run configured[i]
};

bool same_bits(const Eigen::VectorXd& a, const std::vector<double>& b) {
  if (static_cast<std::size_t>(a.size()) != b.size()) return false;
  for (Eigen::Index i = 0; i < a.size(); ++i)
    if (report::double_hex(a(i)) != report::double_hex(b[static_cast<std::size_t>(i)])) return false;
  return true;
}

/// `check`: results from elsewhere must be this swarm's, finished, with every run. What is wrong
/// with agent a's file, or "".
std::string strict_problem(const config::Config& cfg, const report::AgentResults& a) {
  std::string problem;
  if (a.run_id != cfg.swarm.run_id)
    problem = "belongs to run_id " + a.run_id + ", not " + cfg.swarm.run_id;
  else if (a.exit_code != 0)
    problem = "says exit code " + std::to_string(a.exit_code) + " (not finished)";
  else if (a.runs.size() != cfg.algorithm.runs.size())
    problem = "has " + std::to_string(a.runs.size()) + " runs, the config " + std::to_string(cfg.algorithm.runs.size());
  else
    for (std::size_t r = 0; r < a.runs.size() && problem.empty(); ++r) {
      // A run the stopping rule ended early has its stopping epoch's epochs.
      const std::int64_t want = a.runs[r].stopped_epoch >= 0 ? a.runs[r].stopped_epoch : cfg.algorithm.epochs;
      if (a.runs[r].name != cfg.algorithm.runs[r].name || a.runs[r].epochs_completed() != want)
        problem = "run " + std::to_string(r) + " is " + a.runs[r].name + " with " +
                  std::to_string(a.runs[r].epochs_completed()) + " epochs, the config's " + cfg.algorithm.runs[r].name +
                  " has " + std::to_string(want);
    }
  return problem;
}

/// Reads every agent's results file; prints why one cannot be read (or, `strict`, is not this
/// run's finished one), and then clears `all_ok` and check.all_read.
AgentFiles read_agent_files(const config::Config& cfg, const fs::path& out, bool strict, bool& all_ok,
                            ResultsCheck& check) {
  const int K = cfg.swarm.agents;
  AgentFiles agents(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k) {
    try {
      agents[static_cast<std::size_t>(k)] = report::read_agent_results(out / "agents" / ("agent-" + std::to_string(k) + ".json"));
    } catch (const std::exception& e) {
      std::printf("  agent %d: %s\n", k, e.what());
      all_ok = false;
      check.all_read = false;
      continue;
    }
    if (!strict) continue;  // `up` knows its children's exit codes and has reported them
    const std::string problem = strict_problem(cfg, *agents[static_cast<std::size_t>(k)]);
    if (!problem.empty()) {
      std::printf("  agent %d: its results file %s\n", k, problem.c_str());
      all_ok = false;
      check.all_read = false;
    }
  }
  return agents;
}

int agents_matched_exactly_their_degree(const AgentFiles& agents) {
  int matched_ok = 0;
  for (const auto& a : agents)
    matched_ok += (a && a->degree >= 0 && a->writer_matched == a->degree && a->reader_matched == a->degree) ? 1 : 0;
  return matched_ok;
}

/// Configured run r as the agents recorded it, its mean iterations/s per agent in `rate`;
/// nullopt when some agent recorded no epoch of it.
std::optional<problem::RunResult> run_result(const config::Config& cfg, const problem::Scenario& sc,
                                             const AgentFiles& agents, std::size_t r, double& rate) {
  const int K = cfg.swarm.agents;
  problem::RunResult rr;
  rr.name = cfg.algorithm.runs[r].name;
  rr.kind = cfg.algorithm.runs[r].kind;
  // The steps the agents derive (auto: from the edges they agree on, which are the minimum of
  // the edges this launcher computes from the same data; the bit-for-bit check confirms it).
  const config::RunConfig& rc = cfg.algorithm.runs[r];
  rr.steps = rc.auto_steps && sc.step_edges ? problem::resolve_steps(rc, *sc.step_edges, cfg.q()).steps : rc.steps;
  rr.auto_steps = rc.auto_steps;
  std::size_t epochs = std::numeric_limits<std::size_t>::max();
  rate = 0.0;
  for (const auto& a : agents) {
    if (!a || a->runs.size() <= r) {
      epochs = 0;
      continue;
    }
    const auto& ar = a->runs[r];
    epochs = std::min(epochs, ar.theta_per_epoch.size());
    if (&a == &agents.front()) {  // every agent votes the same: agent 0 speaks for the run
      rr.stopped_epoch = ar.stopped_epoch;
      rr.votes_decided = std::isfinite(ar.last_change);
      rr.last_change = ar.last_change;
      rr.last_agree = ar.last_agree;
    }
    rr.diverged = rr.diverged || ar.diverged;
    if (ar.diverged && rr.error.empty()) rr.error = ar.error;
    rate += ar.iterations_per_s() / K;
  }
  if (epochs == 0 || epochs == std::numeric_limits<std::size_t>::max()) return std::nullopt;
  for (std::size_t e = 0; e < epochs; ++e) {
    std::vector<Eigen::VectorXd> th;
    for (const auto& a : agents) th.push_back(Eigen::Map<const Eigen::VectorXd>(a->runs[r].theta_per_epoch[e].data(),
                                                                                static_cast<Eigen::Index>(a->runs[r].theta_per_epoch[e].size())));
    rr.curve.push_back(problem::epoch_metrics(static_cast<std::int64_t>(e), th, sc.theta_o, sc.empirical.theta));
  }
  for (const auto& a : agents) {
    const auto& th = a->runs[r].theta_per_epoch[epochs - 1];
    rr.final_theta.push_back(Eigen::Map<const Eigen::VectorXd>(th.data(), static_cast<Eigen::Index>(th.size())));
  }
  problem::detect_error_growth(rr, cfg.algorithm.divergence_growth);
  return rr;
}

/// Every configured run that every agent recorded; extra.iterations_per_s of each.
Runs recorded_runs(const config::Config& cfg, const problem::Scenario& sc, const AgentFiles& agents,
                   nlohmann::json& extra) {
  Runs runs;
  for (std::size_t r = 0; r < cfg.algorithm.runs.size(); ++r) {
    double rate = 0.0;
    auto rr = run_result(cfg, sc, agents, r, rate);
    if (!rr) continue;
    extra["iterations_per_s"][rr->name] = rate;
    runs.results.push_back(std::move(*rr));
    runs.configured.push_back(r);
  }
  return runs;
}

/// The bit-for-bit check against the in-process simulator: extra.bit_identical_to_simulator.
void compare_with_simulator(const config::Config& cfg, const problem::Scenario& sc, const AgentFiles& agents,
                            const Runs& runs, nlohmann::json& extra, ResultsCheck& check) {
  const int K = cfg.swarm.agents;
  if (runs.results.size() != cfg.algorithm.runs.size()) check.identical = false;  // a run nobody recorded
  for (std::size_t i = 0; i < runs.results.size(); ++i) {
    const std::size_t r = runs.configured[i];
    const auto ref = sim::run_simulation(sc, cfg, cfg.algorithm.runs[r], static_cast<std::uint32_t>(r));
    int mismatched = 0;
    for (int k = 0; k < K; ++k)
      mismatched += same_bits(ref.final_theta[static_cast<std::size_t>(k)],
                              agents[static_cast<std::size_t>(k)]->runs[r].theta_per_epoch.back())
                        ? 0
                        : 1;
    extra["bit_identical_to_simulator"][runs.results[i].name] = mismatched == 0;
    check.identical = check.identical && mismatched == 0;
    if (mismatched) runtime::log_error("simulator_mismatch", {{"run", runs.results[i].name}, {"agents_differing", mismatched}});
  }
}

/// The results folder as fdpe-sim writes it; the plot's error, if any.
std::string write_report(const config::Config& cfg, const problem::Scenario& sc, const fs::path& out,
                         const std::vector<problem::RunResult>& results, const nlohmann::json& extra) {
  config::Config report_cfg = cfg;
  // fdpe-datagen already wrote dataset/; logged data (dataset) is the agents' own files.
  report_cfg.output.export_dataset = false;
  // The scenario gives summary.json its finite_mdp block, as fdpe-sim's; no dataset export.
  report::ReportContext ctx = report::make_report_context(report_cfg, sc);
  ctx.extra = extra;
  std::string plot_error;
  report::write_results(out, ctx, results, &plot_error);
  if (!plot_error.empty()) runtime::log_warn("plot_failed", {{"error", plot_error}});
  if (cfg.scenario.kind == config::ScenarioKind::kDataset && !results.empty())
    report::write_value_file(out / "value.json", report::network_value_function(cfg, results));
  return plot_error;
}

void print_table(const config::Config& cfg, const problem::Scenario& sc, const std::string& title, int matched_ok,
                 const std::vector<problem::RunResult>& results, nlohmann::json& extra, bool compare, bool all_ok) {
  std::printf("%s, %zu edges; %d/%d writers matched exactly their degree\n", title.c_str(),
              sc.net.graph.edges().size(), matched_ok, cfg.swarm.agents);
  std::printf("  %-16s %8s %14s %14s %14s %12s %s\n", "algorithm", "epochs", "sq_emp_error", "sq_error", "disagreement",
              "iter/s/agent", compare ? "same bits as fdpe-sim" : "");
  for (const auto& r : results) {
    const auto& mm = r.curve.back();
    const bool same = extra.contains("bit_identical_to_simulator") && extra["bit_identical_to_simulator"].value(r.name, false);
    std::printf("  %-16s %8lld %14.4e %14.4e %14.4e %12.0f %s%s\n", r.name.c_str(), static_cast<long long>(mm.epoch),
                mm.sq_emp_error, mm.sq_error, mm.disagreement, extra["iterations_per_s"].value(r.name, 0.0),
                !compare || !all_ok ? "" : same ? "yes" : "NO",
                r.diverged ? "  DIVERGED" : "");
  }
}

/// Copies agents/agent-<k>.* of each folder in `from` into <into>/agents/, for the agents whose
/// results file `into` lacks: each agent of a systemd swarm writes its own folder
/// (/var/lib/fdpe/agent-<k>/results), readable by root and that agent alone.
void gather_agent_files(int K, const fs::path& into, const std::vector<std::string>& from) {
  fs::create_directories(into / "agents");
  for (int k = 0; k < K; ++k) {
    const std::string base = "agent-" + std::to_string(k);
    if (fs::exists(into / "agents" / (base + ".json"))) continue;
    for (const auto& dir : from) {
      const fs::path src = fs::path(dir) / "agents";
      if (!fs::exists(src / (base + ".json"))) continue;
      for (const auto& e : fs::directory_iterator(src)) {
        const std::string name = e.path().filename().string();
        if (name == base + ".json" || name.rfind(base + ".", 0) == 0)
          fs::copy_file(e.path(), into / "agents" / name, fs::copy_options::overwrite_existing);
      }
      runtime::log_info("results_gathered", {{"agent", k}, {"from", src.string()}});
      break;
    }
  }
}

}  // namespace

ResultsCheck gather_and_report(const config::Config& cfg, const problem::Scenario& sc, const fs::path& out, bool compare,
                               bool all_ok, nlohmann::json extra, const std::string& title, bool strict) {
  ResultsCheck check;
  const AgentFiles agents = read_agent_files(cfg, out, strict, all_ok, check);
  const int matched_ok = agents_matched_exactly_their_degree(agents);
  extra["agents_matched_exactly_their_degree"] = matched_ok;
  const Runs runs = recorded_runs(cfg, sc, agents, extra);
  if (compare && all_ok) compare_with_simulator(cfg, sc, agents, runs, extra, check);
  check.plot_error = write_report(cfg, sc, out, runs.results, extra);
  print_table(cfg, sc, title, matched_ok, runs.results, extra, compare, all_ok);
  return check;
}

int check_results(const config::Config& cfg, const std::string& results_dir, const std::vector<std::string>& more) {
  if (!more.empty()) gather_agent_files(cfg.swarm.agents, results_dir, more);
  // Logged data lives on the robots: where this host cannot read every agent's file, there is no
  // reference (theta_emp) and no simulation to compare with, and the report says so.
  std::optional<problem::Scenario> with_data;
  std::string no_reference;
  try {
    with_data = problem::build_scenario(cfg);
  } catch (const problem::DatasetError& e) {
    if (cfg.scenario.kind != config::ScenarioKind::kDataset) throw;
    no_reference = e.what();
    runtime::log_warn("no_reference", {{"reason", no_reference}, {"consequence", "no theta_emp, no bit check against fdpe-sim"}});
    std::printf("  no reference: this host cannot read every agent's log (%s)\n", no_reference.c_str());
  }
  const problem::Scenario sc = with_data ? std::move(*with_data) : problem::network_only(cfg);
  nlohmann::json extra;
  extra["launcher"] = "fdpe-swarm check";
  if (!no_reference.empty()) extra["no_reference"] = no_reference;
  char title[200];
  std::snprintf(title, sizeof title, "FDPE swarm results in %s: %d agents", results_dir.c_str(), cfg.swarm.agents);
  const ResultsCheck c = gather_and_report(cfg, sc, results_dir, no_reference.empty(), true, extra, title, /*strict=*/true);
  std::printf("Report in %s/ (summary.json, final_theta.csv, curves/%s)\n", results_dir.c_str(),
              c.plot_error.empty() && cfg.output.plot ? ", figure1.png" : "");
  std::fflush(stdout);
  if (!c.all_read) return runtime::kExitChildFailed;
  return c.identical ? runtime::kExitOk : runtime::kExitError;
}

}  // namespace fdpe::services
