#include "fdpe/sim/simulator.hpp"

#include <chrono>

#include "fdpe/core/errors.hpp"

namespace fdpe::sim {

EpochMetrics epoch_metrics(std::int64_t epoch, const std::vector<Eigen::VectorXd>& thetas,
                           const Eigen::VectorXd& theta_o, const Eigen::VectorXd& theta_emp) {
  EpochMetrics m;
  m.epoch = epoch;
  if (thetas.empty()) return m;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(thetas.front().size());
  for (const auto& t : thetas) mean += t;
  mean /= static_cast<double>(thetas.size());
  for (const auto& t : thetas) {
    m.sq_error += (t - theta_o).squaredNorm();
    m.sq_emp_error += (t - theta_emp).squaredNorm();
    m.disagreement += (t - mean).squaredNorm();
  }
  const double K = static_cast<double>(thetas.size());
  m.sq_error /= K;
  m.sq_emp_error /= K;
  m.disagreement /= K;
  return m;
}

InMemoryExchange::InMemoryExchange(const Network& net) {
  const auto K = static_cast<std::size_t>(net.graph.num_agents);
  slots_.assign(K, nullptr);
  lists_.resize(K);
  readers_.resize(K);
  for (std::size_t k = 0; k < K; ++k) {
    const auto& nbrs = net.graph.neighbours[k];
    lists_[k].assign(nbrs.size(), nullptr);
    for (std::size_t i = 0; i < nbrs.size(); ++i) readers_[static_cast<std::size_t>(nbrs[i])].emplace_back(k, i);
  }
}

void InMemoryExchange::repoint(int k, const double* phi) {
  slots_[static_cast<std::size_t>(k)] = phi;
  for (const auto& [reader, index] : readers_[static_cast<std::size_t>(k)]) lists_[reader][index] = phi;
}

RunResult run_simulation(const Scenario& sc, const config::Config& cfg, const config::RunConfig& run,
                         std::uint32_t /*run_index*/, Observer* observer, const std::atomic<bool>* stop) {
  const auto t0 = std::chrono::steady_clock::now();
  const int K = sc.K();
  const core::AlgorithmParams params = algorithm_params(cfg, run);
  std::vector<std::unique_ptr<core::AgentAlgorithm>> agents;
  agents.reserve(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k)
    agents.push_back(core::make_agent_algorithm(k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, params,
                                                sc.net.graph, sc.net.L, cfg.swarm.seed));
  const int J = agents.front()->iterations_per_epoch();
  InMemoryExchange exchange(sc.net);

  RunResult res;
  res.name = run.name;
  res.kind = run.kind;
  std::vector<Eigen::VectorXd> thetas(static_cast<std::size_t>(K));
  auto record = [&](std::int64_t epoch) {
    for (int k = 0; k < K; ++k) thetas[static_cast<std::size_t>(k)] = agents[static_cast<std::size_t>(k)]->theta();
    res.curve.push_back(epoch_metrics(epoch, thetas, sc.theta_o, sc.empirical.theta));
    if (observer) observer->on_epoch(run, res.curve.back());
  };
  if (observer) observer->on_run_start(run, cfg.algorithm.epochs);
  record(0);
  try {
    for (std::int64_t e = 0; e < cfg.algorithm.epochs; ++e) {
      if (stop && stop->load()) break;
      for (int i = 0; i < J; ++i) {
        for (int k = 0; k < K; ++k) exchange.publish(k, agents[static_cast<std::size_t>(k)]->local_step());
        for (int k = 0; k < K; ++k) agents[static_cast<std::size_t>(k)]->combine(exchange.collect(k));
      }
      record(e + 1);
    }
  } catch (const core::DivergenceError& d) {
    res.diverged = true;
    res.diverged_epoch = d.epoch();
    res.error = d.what();
  }
  for (const auto& a : agents) res.final_theta.emplace_back(a->theta());
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (observer) observer->on_run_end(res);
  return res;
}

}  // namespace fdpe::sim
