// Simulator throughput on the paper's scenario (K=100, N=60, B=2, random geometric r=0.2,
// Metropolis), single thread. Reports agent-iterations per second: one agent-iteration is one
// local_step + exchange + combine of one agent.
#include <benchmark/benchmark.h>

#include "fdpe/config/config.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

namespace {

const fdpe::problem::Scenario& paper_scenario() {
  static const fdpe::problem::Scenario sc = fdpe::problem::build_scenario(fdpe::config::default_config());
  return sc;
}

void BM_SimulatorEpochs(benchmark::State& state, fdpe::core::AlgorithmKind kind) {
  auto cfg = fdpe::config::default_config();
  cfg.algorithm.epochs = 20;
  const auto& sc = paper_scenario();
  fdpe::config::RunConfig run;
  for (const auto& r : cfg.algorithm.runs)
    if (r.kind == kind) run = r;
  std::int64_t agent_iterations = 0;
  for (auto _ : state) {
    auto res = fdpe::sim::run_simulation(sc, cfg, run, 0);
    benchmark::DoNotOptimize(res.final_theta.data());
    agent_iterations += static_cast<std::int64_t>(sc.K()) * sc.J() * cfg.algorithm.epochs;
  }
  state.counters["agent_iterations_per_s"] =
      benchmark::Counter(static_cast<double>(agent_iterations), benchmark::Counter::kIsRate);
}

void BM_AgentIteration(benchmark::State& state) {
  // One agent's local_step + combine with its real neighbour count, vectors already delivered.
  const auto& sc = paper_scenario();
  const auto cfg = fdpe::config::default_config();
  const auto params = fdpe::problem::algorithm_params(cfg, cfg.algorithm.runs.front());
  auto alg = fdpe::core::make_agent_algorithm(0, sc.agents[0].data, sc.problem, params, sc.net.graph, sc.net.L,
                                              cfg.swarm.seed);
  std::vector<std::vector<double>> nbr_vecs(alg->neighbours().size(), std::vector<double>(6, 0.0));
  std::vector<const double*> nbr;
  for (auto& v : nbr_vecs) nbr.push_back(v.data());
  // A lone agent on its own data is not a stable network, so rewind every 100 epochs.
  const auto start = alg->save_state();
  const int rewind = 100 * alg->iterations_per_epoch();
  int count = 0;
  for (auto _ : state) {
    const auto& phi = alg->local_step();
    for (auto& v : nbr_vecs) v = phi;
    alg->combine(nbr);
    if (++count == rewind) {
      alg->restore_state(start);
      count = 0;
    }
  }
  state.counters["agent_iterations_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK_CAPTURE(BM_SimulatorEpochs, fast_diffusion, fdpe::core::AlgorithmKind::kFastDiffusion)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_SimulatorEpochs, gtd2, fdpe::core::AlgorithmKind::kGtd2)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_SimulatorEpochs, alg2, fdpe::core::AlgorithmKind::kAlg2)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_AgentIteration);
BENCHMARK_MAIN();
