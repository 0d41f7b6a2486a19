#include "fdpe/problem/scenario.hpp"

#include <algorithm>
#include <cmath>

#include "fdpe/core/errors.hpp"
#include "fdpe/problem/dataset.hpp"

namespace fdpe::problem {

namespace {
bool any_fast_diffusion(const config::Config& cfg) {
  for (const auto& r : cfg.algorithm.runs)
    if (core::uses_exact_diffusion(r.kind)) return true;
  return false;
}

/// The network's data must reach every feature (C = sum_k tau_k C_k nonsingular), else the
/// problem has no unique solution: refused with the features and states no agent visits.
void check_identifiable(const core::FiniteMdp& mdp, const std::vector<core::RawDataset>& raw, const core::Estimates& net) {
  const core::Conditioning c = core::conditioning(net);
  if (c.max_eig_C > 0 && c.min_eig_C > 1e-12 * c.max_eig_C) return;
  std::vector<bool> seen(static_cast<std::size_t>(mdp.S()), false);
  for (const auto& r : raw)
    for (double s : r.states) seen[static_cast<std::size_t>(s)] = true;
  std::string unseen;
  int count = 0;
  for (int s = 0; s < mdp.S(); ++s)
    if (!seen[static_cast<std::size_t>(s)] && ++count <= 8) unseen += (unseen.empty() ? "" : ", ") + std::to_string(s);
  throw core::InvalidArgument(
      "scenario finite_mdp is not identifiable from the network's data: C = sum_k tau_k C_k has rank " +
      std::to_string(c.rank_C) + " of " + std::to_string(mdp.M()) + " (" + std::to_string(count) +
      " states no agent visits" + (count > 0 ? ": " + unseen + (count > 8 ? ", ..." : "") : "") +
      "); give more agents, more regions' coverage (scenario.mdp.regions <= swarm.agents) or longer episodes");
}

LoneAgent lone_agent(const core::FiniteMdp& mdp, const core::RawDataset& raw, const core::LocalDataset& data,
                     core::Regulariser U) {
  LoneAgent a;
  a.agent = raw.agent;
  a.conditioning = core::conditioning(core::local_estimates(data, U));
  std::vector<bool> seen(static_cast<std::size_t>(mdp.S()), false);
  for (double s : raw.states) seen[static_cast<std::size_t>(s)] = true;
  for (bool b : seen) a.states_seen += b ? 1 : 0;
  for (int i = 0; i < mdp.M(); ++i) {
    bool any = false;
    for (int n = 0; n < data.size() && !any; ++n) any = data.x[static_cast<std::size_t>(n) * mdp.M() + i] != 0.0;
    a.features_seen += any ? 1 : 0;
  }
  return a;
}
/// dataset: an agent's own problem (no states: its features' reach only).
LoneAgent lone_agent(const core::LocalDataset& data, core::Regulariser U) {
  LoneAgent a;
  a.agent = data.agent;
  a.states_seen = -1;
  a.conditioning = core::conditioning(core::local_estimates(data, U));
  for (int i = 0; i < data.M; ++i) {
    bool any = false;
    for (int n = 0; n < data.size() && !any; ++n) any = data.x[static_cast<std::size_t>(n) * data.M + i] != 0.0;
    a.features_seen += any ? 1 : 0;
  }
  return a;
}

/// dataset: the network's C must be invertible (some feature no agent's log reaches, else).
void check_well_posed(const Scenario& sc) {
  const core::Conditioning& c = sc.conditioning.estimates;
  if (c.max_eig_C > 0 && c.min_eig_C > 1e-12 * c.max_eig_C) return;
  std::string unseen;
  int count = 0;
  const int M = static_cast<int>(sc.problem.theta_prior.size());
  for (int i = 0; i < M; ++i) {
    bool reached = false;
    for (const auto& a : sc.agents)
      for (int n = 0; n < a.data->size() && !reached; ++n) reached = a.data->x[static_cast<std::size_t>(n) * M + i] != 0.0;
    if (!reached && ++count <= 8) unseen += (unseen.empty() ? "" : ", ") + std::to_string(i);
  }
  throw core::InvalidArgument(
      "the network's logs do not identify the problem: C = sum_k tau_k C_k has rank " + std::to_string(c.rank_C) + " of " +
      std::to_string(M) + (count > 0 ? " (features no agent's log reaches: " + unseen + (count > 8 ? ", ..." : "") + ")" : "") +
      "; choose features that the logged states reach (scenario.features)");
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

config::RunConfig resolve_steps(const config::RunConfig& run, const core::BlockSteps& edges, double q) {
  if (!run.auto_steps) return run;
  config::RunConfig r = run;
  const core::BlockSteps mu = core::auto_steps(edges, q);
  r.steps.mu_theta = mu.theta;
  r.steps.mu_omega = mu.omega;
  r.steps.decay = 0.0;
  return r;
}

std::int32_t agreement_rounds(const config::Config& cfg, const Network& net) {
  return needs_step_edges(cfg) ? net.graph.diameter() : 0;
}

std::vector<double> agreement_of(const core::BlockSteps& e) { return {e.theta, e.omega}; }

core::BlockSteps edges_of(const std::vector<double>& agreed) {
  core::ensure(agreed.size() == 2, "auto steps: the agreement holds " + std::to_string(agreed.size()) +
                                       " values, not the two edges");
  return {agreed[0], agreed[1]};
}

bool needs_step_edges(const config::Config& cfg) {
  for (const auto& r : cfg.algorithm.runs)
    if (r.auto_steps) return true;
  return false;
}

core::AlgorithmParams algorithm_params(const config::Config& cfg, const config::RunConfig& run) {
  core::ensure(run.auto_steps || (run.steps.mu_theta > 0.0 && run.steps.mu_omega > 0.0),
               "run " + run.name + ": its steps must be > 0");
  core::AlgorithmParams a;
  a.kind = run.kind;
  a.steps = run.steps;
  a.minibatch = cfg.algorithm.minibatch;
  a.iterations = cfg.iterations_per_epoch();
  a.q = cfg.q();
  a.init = cfg.algorithm.init;
  a.init_scale = cfg.algorithm.init_scale;
  a.divergence_norm = cfg.algorithm.divergence_norm;
  return a;
}

int Model::features() const {
  if (kind == config::ScenarioKind::kDataset) return dataset_features;
  return mdp ? mdp->M() : static_cast<int>(lqr.theta_o.size());
}

Model build_model(const config::Config& cfg) {
  Model m;
  m.kind = cfg.scenario.kind;
  if (m.kind == config::ScenarioKind::kAuvLqr) {
    m.lqr = core::solve_auv_lqr(cfg.scenario.auv);
  } else if (m.kind == config::ScenarioKind::kDataset) {
    m.dataset_features = cfg.scenario.features();
  } else {
    core::FiniteMdpParams p = cfg.scenario.mdp;
    p.samples = cfg.scenario.samples();  // N has one home (scenario.samples), whoever built the Config
    m.mdp = std::make_shared<const core::FiniteMdp>(core::make_finite_mdp(p, cfg.swarm.seed));
  }
  return m;
}

AgentData load_agent_data(const config::Config& cfg, int id, LogInfo* info) {
  LoadedLog l = load_agent_log(cfg, id);
  AgentData a;
  a.importance = l.importance;
  a.data = std::make_shared<core::LocalDataset>(std::move(l.data));
  if (info != nullptr) {
    info->file = std::move(l.file);
    info->digest = std::move(l.digest);
    info->summary = l.summary;
    info->episodes = l.episodes;
  }
  return a;
}

NetworkConditioning network_conditioning(const core::Estimates& est, double eta) {
  NetworkConditioning c;
  c.estimates = core::conditioning(est);
  // H = A^T C^+ A + eta U, symmetric (C and U are); its eigenvalues, in double (for the report).
  const Eigen::MatrixXd Cp = est.C.completeOrthogonalDecomposition().pseudoInverse();
  Eigen::MatrixXd H = est.A.transpose() * Cp * est.A + eta * est.U;
  H = 0.5 * (H + H.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(H, Eigen::EigenvaluesOnly);
  c.min_eig_H = es.eigenvalues().minCoeff();
  c.max_eig_H = es.eigenvalues().maxCoeff();
  return c;
}

core::RawDataset generate_dataset(const config::Config& cfg, const Model& model, int agent) {
  if (model.mdp) return core::generate_finite_mdp_dataset(*model.mdp, cfg.swarm.seed, agent);
  return core::generate_auv_dataset(cfg.scenario.auv, model.lqr, cfg.swarm.seed, agent);
}

AgentData build_agent_data(const config::Config& cfg, const Model& model, const core::RawDataset& raw) {
  AgentData a;
  if (model.mdp) {
    a.data = std::make_shared<core::LocalDataset>(core::finite_mdp_features(*model.mdp, raw));
    double sum = 0.0, sum2 = 0.0, lo = INFINITY, hi = -INFINITY;
    for (double xi : a.data->xi) {
      sum += xi;
      sum2 += xi * xi;
      lo = std::min(lo, std::log(xi));
      hi = std::max(hi, std::log(xi));
    }
    a.importance.min_log_xi = lo;
    a.importance.max_log_xi = hi;
    a.importance.effective_sample_size = sum2 > 0 ? sum * sum / sum2 : 0.0;
    a.importance.collapsed = a.importance.effective_sample_size < cfg.scenario.ess_warn_fraction * raw.size();
    return a;
  }
  a.data = std::make_shared<core::LocalDataset>(core::auv_features(
      cfg.scenario.auv, model.lqr, raw, cfg.scenario.importance, &a.importance, cfg.scenario.ess_warn_fraction));
  return a;
}

Scenario network_only(const config::Config& cfg) {
  Scenario sc;
  sc.net = build_network(cfg);
  sc.model = build_model(cfg);
  sc.problem = problem_spec(cfg, sc.model.features());
  sc.iterations = cfg.iterations_per_epoch();
  sc.tau.assign(static_cast<std::size_t>(cfg.swarm.agents), cfg.q() * sc.iterations);
  return sc;
}

Scenario build_scenario(const config::Config& cfg) {
  Scenario sc;
  sc.net = build_network(cfg);
  sc.model = build_model(cfg);
  const int K = cfg.swarm.agents;
  const bool logged = cfg.scenario.kind == config::ScenarioKind::kDataset;
  sc.agents.reserve(static_cast<std::size_t>(K));
  if (logged) {
    sc.logs.resize(static_cast<std::size_t>(K));
    for (int k = 0; k < K; ++k) sc.agents.push_back(load_agent_data(cfg, k, &sc.logs[static_cast<std::size_t>(k)]));
  } else {
    sc.raw.reserve(static_cast<std::size_t>(K));
    for (int k = 0; k < K; ++k) {
      sc.raw.push_back(generate_dataset(cfg, sc.model, k));
      sc.agents.push_back(build_agent_data(cfg, sc.model, sc.raw.back()));
    }
  }
  const int M = sc.agents.front().data->M;
  sc.problem = problem_spec(cfg, M);
  sc.iterations = cfg.iterations_per_epoch();
  const int J = sc.J();
  core::ensure(J > 0, "algorithm.minibatch does not divide scenario.samples");
  for (int k = 0; k < K && logged; ++k)
    if (sc.agents[static_cast<std::size_t>(k)].data->size() < J)
      throw DatasetError(sc.logs[static_cast<std::size_t>(k)].file + ": agent " + std::to_string(k) + " has " +
                         std::to_string(sc.agents[static_cast<std::size_t>(k)].data->size()) +
                         " transitions, fewer than the " + std::to_string(J) +
                         " minibatches of an epoch (algorithm.iterations): every minibatch needs one");
  std::vector<core::LocalDataset> ds;
  ds.reserve(static_cast<std::size_t>(K));
  for (const auto& a : sc.agents) ds.push_back(*a.data);
  sc.tau.assign(static_cast<std::size_t>(K), cfg.q() * J);
  sc.estimates = core::network_estimates(ds, sc.tau, cfg.algorithm.U);
  if (sc.model.mdp) {
    check_identifiable(*sc.model.mdp, sc.raw, sc.estimates);
    sc.mdp = core::solve_finite_mdp(*sc.model.mdp, cfg.swarm.seed, sc.tau, cfg.algorithm.eta, cfg.algorithm.U,
                                    sc.problem.theta_prior);
    sc.theta_o = sc.mdp->theta_o;
    for (int k = 0; k < K; ++k) sc.lone.push_back(lone_agent(*sc.model.mdp, sc.raw[static_cast<std::size_t>(k)],
                                                             ds[static_cast<std::size_t>(k)], cfg.algorithm.U));
  } else if (logged) {
    for (int k = 0; k < K; ++k) sc.lone.push_back(lone_agent(ds[static_cast<std::size_t>(k)], cfg.algorithm.U));
  } else {
    sc.theta_o = sc.model.lqr.theta_o;
  }
  sc.conditioning = network_conditioning(sc.estimates, cfg.algorithm.eta);
  if (logged) check_well_posed(sc);
  sc.empirical = core::solve_saddle_point(sc.estimates, cfg.algorithm.eta, sc.problem.theta_prior);
  if (needs_step_edges(cfg)) {
    core::BlockSteps e{core::kNoEdge, core::kNoEdge};
    for (const auto& a : sc.agents) {
      sc.agent_step_edges.push_back(core::local_step_edges(*a.data, sc.problem, sc.J()));
      e = core::min(e, sc.agent_step_edges.back());
    }
    sc.step_edges = e;
  }
  return sc;
}

core::AgentRunner::Factory algorithm_factory(const config::Config& cfg, std::vector<config::RunConfig> runs,
                                             int agent, std::shared_ptr<const core::LocalDataset> data,
                                             core::ProblemSpec spec, const Network& net) {
  std::vector<core::AlgorithmParams> params;
  for (const auto& r : runs) params.push_back(algorithm_params(cfg, r));
  const std::uint64_t seed = cfg.swarm.seed;
  return [params = std::move(params), runs = std::move(runs), agent, data = std::move(data), spec = std::move(spec),
          &net, seed](std::uint32_t run, const std::vector<double>& agreed) {
    core::ensure(run < params.size(), "run " + std::to_string(run) + " is not a run of this session");
    core::AlgorithmParams p = params[run];
    // Auto steps: from the network's edges, which the agreement rounds brought to every agent.
    if (runs[run].auto_steps) p.steps = resolve_steps(runs[run], edges_of(agreed), p.q).steps;
    return core::make_agent_algorithm(agent, data, spec, p, net.graph, net.L, seed);
  };
}

double alone_step_scale(const Scenario& sc, int agent, core::Regulariser U) {
  const core::Estimates own = core::local_estimates(*sc.agents[static_cast<std::size_t>(agent)].data, U);
  const core::Estimates& net = sc.estimates;
  const double w = net.weight > 0 ? net.weight : 1.0;
  const Eigen::JacobiSVD<Eigen::MatrixXd> sC(net.C / w), sA(net.A / w), oC(own.C), oA(own.A);
  double f = 1.0;
  if (oC.singularValues()(0) > 0) f = std::min(f, sC.singularValues()(0) / oC.singularValues()(0));
  if (oA.singularValues()(0) > 0) f = std::min(f, sA.singularValues()(0) / oA.singularValues()(0));
  return f;
}

}  // namespace fdpe::problem
