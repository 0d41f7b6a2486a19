// mu_theta: auto / mu_omega: auto against a grid search of constant steps (issue 12, part 2).
//
//   bench_steps [--target 1e-10] [--grid-octaves 4] [--auto-only] CONFIG.yaml ...
//
// For each config (its first fast_diffusion run; the config's epochs are the grid's budget): the
// auto steps, the epochs they need to bring the network's mean squared empirical error to the
// target (within --auto-budget times the budget; else the error then), then a coordinate search
// over constant (mu_theta, mu_omega)
// in half octaves around the auto point (omega, then theta, then omega again) for the best
// constant pair, and the ratio. One JSON object per config on stdout; scripts/bench_steps.py
// writes the configs of the declared grid and prints the table (docs/benchmarks.md).
// --auto-only skips the search (scripts/sweep_auto_steps.py: random networks, auto alone).
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/step_rule.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

using namespace fdpe;

namespace {

struct Outcome {
  bool diverged = false;
  std::int64_t epochs = -1;   ///< first epoch at or below the target, -1 if never
  double final_error = 0.0;   ///< at the end of the run (the target's epoch when reached)
  /// Smaller is better: reached beats not reached; then fewer epochs; then lower final error.
  bool better_than(const Outcome& o) const {
    if (diverged != o.diverged) return !diverged;
    if ((epochs >= 0) != (o.epochs >= 0)) return epochs >= 0;
    if (epochs >= 0) return epochs < o.epochs;
    return final_error < o.final_error;
  }
};

class StopAtTarget final : public sim::Observer {
 public:
  StopAtTarget(const core::StopSource& src, double target) : src_(src), target_(target) {}
  void on_epoch(const config::RunConfig&, const problem::EpochMetrics& m) override {
    if (reached < 0 && m.epoch > 0 && m.sq_emp_error <= target_) {
      reached = m.epoch;
      src_.request_stop();
    }
  }
  std::int64_t reached = -1;

 private:
  const core::StopSource& src_;
  double target_;
};

Outcome run_once(const problem::Scenario& sc, const config::Config& cfg, config::RunConfig run, double target) {
  core::StopSource src;
  StopAtTarget obs(src, target);
  const problem::RunResult r = sim::run_simulation(sc, cfg, run, 0, &obs, src.token());
  Outcome o;
  o.diverged = r.diverged;
  o.epochs = r.diverged ? -1 : obs.reached;
  o.final_error = r.curve.empty() ? NAN : r.curve.back().sq_emp_error;
  return o;
}

nlohmann::json to_json(const Outcome& o) {
  return {{"diverged", o.diverged}, {"epochs", o.epochs >= 0 ? nlohmann::json(o.epochs) : nlohmann::json(nullptr)},
          {"final_error", std::isfinite(o.final_error) ? nlohmann::json(o.final_error) : nlohmann::json(nullptr)}};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"auto steps against a grid search of constant steps"};
  std::vector<std::string> configs;
  double target = 1e-10;
  int octaves = 4;
  int auto_budget = 4;
  bool auto_only = false;
  app.add_option("configs", configs, "YAML configs")->required();
  app.add_option("--target", target, "squared empirical error to reach");
  app.add_option("--grid-octaves", octaves, "search this many octaves below and above the auto step");
  app.add_option("--auto-budget", auto_budget,
                 "the auto run may take this many times the config's epochs (so that its epochs to the target are "
                 "measured where the grid's best needs the whole budget)");
  app.add_flag("--auto-only", auto_only, "run the auto steps only (no grid search; --auto-budget still applies)");
  CLI11_PARSE(app, argc, argv);

  for (const std::string& path : configs) {
    config::Config cfg;
    std::optional<problem::Scenario> built;
    const auto t0 = std::chrono::steady_clock::now();
    try {
      cfg = config::load_config(path);
      built.emplace(problem::build_scenario(cfg));
    } catch (const std::exception& e) {  // a drawn network the loader refuses (sweep_auto_steps.py)
      std::cout << nlohmann::json{{"config", path}, {"refused", e.what()}}.dump() << std::endl;
      continue;
    }
    const problem::Scenario& sc = *built;
    const double setup_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const config::RunConfig* fd = nullptr;
    for (const auto& r : cfg.algorithm.runs)
      if (r.kind == core::AlgorithmKind::kFastDiffusion) {
        fd = &r;
        break;
      }
    if (fd == nullptr || !fd->auto_steps) {
      std::cerr << path << ": its first fast_diffusion run must have auto steps\n";
      return 2;
    }
    const config::RunConfig auto_run = problem::resolve_steps(*fd, *sc.step_edges, cfg.q());
    config::Config auto_cfg = cfg;
    auto_cfg.algorithm.epochs *= auto_budget;
    const Outcome a = run_once(sc, auto_cfg, auto_run, target);
    nlohmann::json j;
    j["config"] = path;
    j["agents"] = sc.K();
    j["samples"] = cfg.scenario.samples();
    j["minibatch"] = cfg.algorithm.minibatch;
    j["scenario"] = config::to_string(cfg.scenario.kind);
    if (cfg.scenario.kind == config::ScenarioKind::kAuvLqr) j["heading_range_deg"] = cfg.scenario.auv.heading_range_deg;
    j["budget_epochs"] = cfg.algorithm.epochs;
    j["auto_budget_epochs"] = auto_cfg.algorithm.epochs;
    j["target"] = target;
    j["setup_seconds"] = setup_s;
    j["edges"] = {{"theta", sc.step_edges->theta}, {"omega", sc.step_edges->omega}};
    j["auto"] = {{"mu_theta", auto_run.steps.mu_theta}, {"mu_omega", auto_run.steps.mu_omega}, {"outcome", to_json(a)}};
    if (auto_only) {
      std::cout << j.dump() << std::endl;
      continue;
    }

    // Coordinate search in half octaves around the auto point; every tried pair is kept.
    std::map<std::pair<int, int>, Outcome> tried;
    auto eval = [&](int ti, int oi) -> const Outcome& {
      auto it = tried.find({ti, oi});
      if (it != tried.end()) return it->second;
      config::RunConfig r = auto_run;
      r.auto_steps = false;
      r.steps.mu_theta = auto_run.steps.mu_theta * std::pow(2.0, ti / 2.0);
      r.steps.mu_omega = auto_run.steps.mu_omega * std::pow(2.0, oi / 2.0);
      return tried.emplace(std::make_pair(ti, oi), run_once(sc, cfg, r, target)).first->second;
    };
    int bt = 0, bo = 0;
    Outcome best = eval(0, 0);
    auto scan = [&](bool theta) {
      for (int i = -2 * octaves; i <= 2 * octaves; ++i) {
        const int ti = theta ? i : bt, oi = theta ? bo : i;
        const Outcome& o = eval(ti, oi);
        if (o.better_than(best)) {
          best = o;
          bt = ti;
          bo = oi;
        }
      }
    };
    scan(false);
    scan(true);
    scan(false);
    int diverged = 0;
    for (const auto& [k, o] : tried) diverged += o.diverged ? 1 : 0;
    j["best"] = {{"mu_theta", auto_run.steps.mu_theta * std::pow(2.0, bt / 2.0)},
                 {"mu_omega", auto_run.steps.mu_omega * std::pow(2.0, bo / 2.0)},
                 {"theta_half_octaves", bt},
                 {"omega_half_octaves", bo},
                 {"outcome", to_json(best)}};
    j["grid_runs"] = tried.size();
    j["grid_diverged"] = diverged;
    if (a.epochs > 0 && best.epochs > 0) j["ratio"] = static_cast<double>(a.epochs) / static_cast<double>(best.epochs);
    std::cout << j.dump() << std::endl;
  }
  return 0;
}
