#include "fdpe/sim/scenario.hpp"

#include "fdpe/core/errors.hpp"

namespace fdpe::sim {

namespace {
bool any_fast_diffusion(const config::Config& cfg) {
  for (const auto& r : cfg.algorithm.runs)
    if (core::uses_exact_diffusion(r.kind)) return true;
  return false;
}
}  // namespace

Network build_network(const config::Config& cfg) {
  Network net;
  const auto& t = cfg.topology;
  if (t.kind == "explicit") {
    net.graph = core::graph_from_edges(cfg.swarm.agents, t.edges);
    net.L = t.weights.empty() ? core::combination_matrix(net.graph, t.rule)
                              : core::combination_matrix_from_weights(net.graph, t.edges, t.weights);
  } else if (t.kind == "random_geometric") {
    net.graph = core::random_geometric_graph(cfg.swarm.agents, t.radius, t.seed.value_or(cfg.swarm.seed), t.max_attempts);
    net.L = core::combination_matrix(net.graph, t.rule);
  } else {
    throw core::TopologyError("unknown topology kind '" + t.kind + "'");
  }
  const bool exact = any_fast_diffusion(cfg);
  if (exact && t.weights.empty() && t.rule == core::CombinationRule::kAveraging)
    throw core::TopologyError("the averaging rule is not symmetric: fast_diffusion needs a symmetric combination matrix");
  const core::Validation v = core::validate_combination_matrix(net.graph, net.L, exact);
  if (!v.ok()) throw core::TopologyError(v.error);
  return net;
}

core::ProblemSpec problem_spec(const config::Config& cfg, int M) {
  core::ProblemSpec p;
  p.eta = cfg.algorithm.eta;
  p.U = cfg.algorithm.U;
  p.theta_prior = cfg.theta_prior(M);
  return p;
}

core::AlgorithmParams algorithm_params(const config::Config& cfg, const config::RunConfig& run) {
  core::AlgorithmParams a;
  a.kind = run.kind;
  a.steps = run.steps;
  a.minibatch = cfg.algorithm.minibatch;
  a.q = cfg.q();
  a.init = cfg.algorithm.init;
  a.init_scale = cfg.algorithm.init_scale;
  a.divergence_norm = cfg.algorithm.divergence_norm;
  return a;
}

AgentData build_agent_data(const config::Config& cfg, const core::LqrSolution& lqr, const core::RawDataset& raw) {
  AgentData a;
  auto data = std::make_shared<core::LocalDataset>(core::auv_features(
      cfg.scenario.auv, lqr, raw, cfg.scenario.importance, &a.importance, cfg.scenario.ess_warn_fraction));
  a.data = std::move(data);
  return a;
}

int Scenario::J() const { return agents.empty() ? 0 : agents.front().data->size() / minibatch; }

Scenario build_scenario(const config::Config& cfg) {
  Scenario sc;
  sc.net = build_network(cfg);
  sc.lqr = core::solve_auv_lqr(cfg.scenario.auv);
  const int K = cfg.swarm.agents;
  sc.raw.reserve(static_cast<std::size_t>(K));
  sc.agents.reserve(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k) {
    sc.raw.push_back(core::generate_auv_dataset(cfg.scenario.auv, sc.lqr, cfg.swarm.seed, k));
    sc.agents.push_back(build_agent_data(cfg, sc.lqr, sc.raw.back()));
  }
  const int M = sc.agents.front().data->M;
  sc.problem = problem_spec(cfg, M);
  sc.minibatch = cfg.algorithm.minibatch;
  const int J = sc.J();
  core::ensure(J > 0, "algorithm.minibatch does not divide scenario.samples");
  std::vector<core::LocalDataset> ds;
  ds.reserve(static_cast<std::size_t>(K));
  for (const auto& a : sc.agents) ds.push_back(*a.data);
  sc.tau.assign(static_cast<std::size_t>(K), cfg.q() * J);
  sc.estimates = core::network_estimates(ds, sc.tau, cfg.algorithm.U);
  sc.empirical = core::solve_saddle_point(sc.estimates, cfg.algorithm.eta, sc.problem.theta_prior);
  sc.theta_o = sc.lqr.theta_o;
  return sc;
}

}  // namespace fdpe::sim
