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

class InMemoryExchange::Endpoint final : public core::NeighbourExchange {
 public:
  Endpoint(InMemoryExchange& ex, int k, std::vector<int> nbrs) : ex_(ex), k_(k), nbrs_(std::move(nbrs)) {}
  const std::vector<int>& neighbours() const override { return nbrs_; }
  void publish(const core::IterationTag& tag, const std::vector<double>& phi) override {
    ex_.slots_[static_cast<std::size_t>(k_)] = phi.data();
    ex_.tags_[static_cast<std::size_t>(k_)] = tag;
  }
  core::ExchangeStatus collect(const core::IterationTag& tag, std::vector<const double*>& out) override {
    out.resize(nbrs_.size());
    for (std::size_t i = 0; i < nbrs_.size(); ++i) {
      const auto n = static_cast<std::size_t>(nbrs_[i]);
      // Lockstep driving guarantees the tag; a mismatch is a driver bug, not a runtime condition.
      if (ex_.tags_[n] != tag)
        throw core::InvalidArgument("in-memory exchange: agent " + std::to_string(nbrs_[i]) + " has not published " +
                                    tag.str());
      out[i] = ex_.slots_[n];
    }
    return core::ExchangeStatus::kOk;
  }

 private:
  InMemoryExchange& ex_;
  int k_;
  std::vector<int> nbrs_;
};

InMemoryExchange::InMemoryExchange(const Network& net, int dim) {
  const auto K = static_cast<std::size_t>(net.graph.num_agents);
  (void)dim;
  slots_.assign(K, nullptr);
  core::IterationTag none;
  none.epoch = -1;
  tags_.assign(K, none);
  for (std::size_t k = 0; k < K; ++k)
    endpoints_.push_back(std::make_unique<Endpoint>(*this, static_cast<int>(k), net.graph.neighbours[k]));
}

InMemoryExchange::~InMemoryExchange() = default;

core::NeighbourExchange& InMemoryExchange::endpoint(int k) { return *endpoints_.at(static_cast<std::size_t>(k)); }

RunResult run_simulation(const Scenario& sc, const config::Config& cfg, const config::RunConfig& run,
                         std::uint32_t run_index, Observer* observer, const std::atomic<bool>* stop) {
  const auto t0 = std::chrono::steady_clock::now();
  const int K = sc.K();
  const core::AlgorithmParams params = algorithm_params(cfg, run);
  std::vector<std::unique_ptr<core::AgentAlgorithm>> agents;
  agents.reserve(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k)
    agents.push_back(core::make_agent_algorithm(k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, params,
                                                sc.net.graph, sc.net.L, cfg.swarm.seed));
  const int dim = agents.front()->dim();
  const int J = agents.front()->iterations_per_epoch();
  InMemoryExchange exchange(sc.net, dim);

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
  std::vector<const double*> nbr;
  try {
    for (std::int64_t e = 0; e < cfg.algorithm.epochs; ++e) {
      if (stop && stop->load()) break;
      for (int i = 0; i < J; ++i) {
        const core::IterationTag tag{run_index, e, i};
        for (int k = 0; k < K; ++k) {
          auto& a = *agents[static_cast<std::size_t>(k)];
          exchange.endpoint(k).publish(tag, a.local_step());
        }
        for (int k = 0; k < K; ++k) {
          exchange.endpoint(k).collect(tag, nbr);
          agents[static_cast<std::size_t>(k)]->combine(nbr);
        }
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
