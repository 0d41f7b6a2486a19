#pragma once
// Small helpers shared by the unit tests: a tiny AUV network built from core pieces only, and a
// lockstep driver equivalent to the simulator's (so core tests need no config layer).
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/topology.hpp"

namespace fdpe::test {

struct TinyNetwork {
  core::AuvParams prm;
  core::LqrSolution lqr;
  core::Graph graph;
  Eigen::MatrixXd L;
  std::vector<std::shared_ptr<const core::LocalDataset>> data;
  core::ProblemSpec spec;
};

/// K agents on a ring plus chords, N samples each, Metropolis weights.
inline TinyNetwork tiny_network(int K, int N, std::uint64_t seed = 7) {
  TinyNetwork t;
  t.prm.samples = N;
  t.lqr = core::solve_auv_lqr(t.prm);
  std::vector<std::pair<int, int>> edges;
  for (int k = 0; k + 1 < K; ++k) edges.emplace_back(k, k + 1);
  if (K > 2) edges.emplace_back(0, K - 1);
  if (K > 4) edges.emplace_back(1, K / 2 + 1);
  t.graph = core::graph_from_edges(K, edges);
  t.L = core::combination_matrix(t.graph, core::CombinationRule::kMetropolis);
  for (int k = 0; k < K; ++k) {
    auto raw = core::generate_auv_dataset(t.prm, t.lqr, seed, k);
    t.data.push_back(std::make_shared<core::LocalDataset>(
        core::auv_features(t.prm, t.lqr, raw, core::ImportanceMode::kOnPolicy)));
  }
  t.spec.eta = 1e-4;
  t.spec.theta_prior = Eigen::VectorXd::Zero(3);
  return t;
}

inline std::vector<std::unique_ptr<core::AgentAlgorithm>> make_agents(const TinyNetwork& t,
                                                                      const core::AlgorithmParams& p,
                                                                      std::uint64_t seed = 7) {
  std::vector<std::unique_ptr<core::AgentAlgorithm>> a;
  for (int k = 0; k < t.graph.num_agents; ++k)
    a.push_back(core::make_agent_algorithm(k, t.data[static_cast<std::size_t>(k)], t.spec, p, t.graph, t.L, seed));
  return a;
}

/// One lockstep iteration of every agent.
inline void lockstep_iteration(std::vector<std::unique_ptr<core::AgentAlgorithm>>& agents) {
  std::vector<std::vector<double>> sent;
  for (auto& a : agents) sent.push_back(a->local_step());
  for (auto& a : agents) {
    std::vector<const double*> nbr;
    for (int n : a->neighbours()) nbr.push_back(sent[static_cast<std::size_t>(n)].data());
    a->combine(nbr);
  }
}

inline std::string hex(double d) {
  std::uint64_t u;
  std::memcpy(&u, &d, sizeof u);
  char b[17];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(u));
  return b;
}

inline std::string hex(const std::vector<double>& v) {
  std::string s;
  for (double d : v) s += hex(d) + " ";
  return s;
}

}  // namespace fdpe::test
