#include "fdpe/core/topology.hpp"

#include <algorithm>
#include <cmath>
#include <queue>
#include <set>
#include <sstream>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/rng.hpp"

namespace fdpe::core {

std::vector<std::pair<int, int>> Graph::edges() const {
  std::vector<std::pair<int, int>> out;
  for (int k = 0; k < num_agents; ++k)
    for (int n : neighbours[static_cast<std::size_t>(k)])
      if (k < n) out.emplace_back(k, n);
  return out;
}

int Graph::diameter() const {
  int longest = 0;
  std::vector<int> dist(static_cast<std::size_t>(num_agents));
  for (int s = 0; s < num_agents; ++s) {
    std::fill(dist.begin(), dist.end(), -1);
    std::queue<int> q;
    q.push(s);
    dist[static_cast<std::size_t>(s)] = 0;
    while (!q.empty()) {
      const int k = q.front();
      q.pop();
      longest = std::max(longest, dist[static_cast<std::size_t>(k)]);
      for (int n : neighbours[static_cast<std::size_t>(k)])
        if (dist[static_cast<std::size_t>(n)] < 0) {
          dist[static_cast<std::size_t>(n)] = dist[static_cast<std::size_t>(k)] + 1;
          q.push(n);
        }
    }
    for (int d : dist) ensure(d >= 0, "diameter: the graph is not connected");
  }
  return longest;
}

bool Graph::connected() const {
  if (num_agents <= 1) return num_agents == 1;
  std::vector<char> seen(static_cast<std::size_t>(num_agents), 0);
  std::queue<int> q;
  q.push(0);
  seen[0] = 1;
  int count = 1;
  while (!q.empty()) {
    const int k = q.front();
    q.pop();
    for (int n : neighbours[static_cast<std::size_t>(k)]) {
      if (!seen[static_cast<std::size_t>(n)]) {
        seen[static_cast<std::size_t>(n)] = 1;
        ++count;
        q.push(n);
      }
    }
  }
  return count == num_agents;
}

Graph graph_from_edges(int num_agents, const std::vector<std::pair<int, int>>& edges) {
  if (num_agents < 1) throw TopologyError("topology needs at least 1 agent (got " + std::to_string(num_agents) + ")");
  Graph g;
  g.num_agents = num_agents;
  g.neighbours.assign(static_cast<std::size_t>(num_agents), {});
  std::set<std::pair<int, int>> seen;
  for (const auto& [a, b] : edges) {
    const std::string e = "edge [" + std::to_string(a) + ", " + std::to_string(b) + "]";
    if (a < 0 || b < 0 || a >= num_agents || b >= num_agents)
      throw TopologyError(e + " names an agent outside [0, " + std::to_string(num_agents) + ")");
    if (a == b) throw TopologyError(e + " is a self-loop; self weights are implicit");
    if (!seen.insert({std::min(a, b), std::max(a, b)}).second) throw TopologyError(e + " is listed twice");
    g.neighbours[static_cast<std::size_t>(a)].push_back(b);
    g.neighbours[static_cast<std::size_t>(b)].push_back(a);
  }
  for (auto& nb : g.neighbours) std::sort(nb.begin(), nb.end());
  return g;
}

Graph random_geometric_graph(int num_agents, double radius, std::uint64_t seed, int max_attempts) {
  if (num_agents < 1) throw TopologyError("random geometric graph needs at least 1 agent");
  if (!(radius > 0.0)) throw TopologyError("random geometric graph radius must be > 0");
  if (max_attempts < 1) throw TopologyError("random geometric graph needs max_attempts >= 1");
  Rng rng = Rng::stream(seed, -1, StreamPurpose::kTopology);
  const double r2 = radius * radius;
  for (int attempt = 0; attempt < max_attempts; ++attempt) {
    Graph g;
    g.num_agents = num_agents;
    g.neighbours.assign(static_cast<std::size_t>(num_agents), {});
    g.positions.resize(static_cast<std::size_t>(num_agents));
    for (auto& p : g.positions) {
      p.first = rng.uniform01();
      p.second = rng.uniform01();
    }
    for (int a = 0; a < num_agents; ++a)
      for (int b = a + 1; b < num_agents; ++b) {
        const double dx = g.positions[static_cast<std::size_t>(a)].first - g.positions[static_cast<std::size_t>(b)].first;
        const double dy = g.positions[static_cast<std::size_t>(a)].second - g.positions[static_cast<std::size_t>(b)].second;
        if (dx * dx + dy * dy < r2) {
          g.neighbours[static_cast<std::size_t>(a)].push_back(b);
          g.neighbours[static_cast<std::size_t>(b)].push_back(a);
        }
      }
    if (g.connected()) return g;
  }
  std::ostringstream os;
  os << "no connected random geometric graph with K=" << num_agents << " and radius=" << radius << " in "
     << max_attempts << " attempts (seed " << seed << "): increase topology.radius or topology.max_attempts";
  throw TopologyError(os.str());
}

CombinationRule parse_combination_rule(const std::string& name) {
  if (name == "metropolis") return CombinationRule::kMetropolis;
  if (name == "laplacian") return CombinationRule::kLaplacian;
  if (name == "max_degree") return CombinationRule::kMaximumDegree;
  if (name == "averaging") return CombinationRule::kAveraging;
  throw InvalidArgument("unknown combination rule '" + name + "' (expected metropolis, laplacian, max_degree or averaging)");
}

std::string to_string(CombinationRule rule) {
  switch (rule) {
    case CombinationRule::kMetropolis: return "metropolis";
    case CombinationRule::kLaplacian: return "laplacian";
    case CombinationRule::kMaximumDegree: return "max_degree";
    case CombinationRule::kAveraging: return "averaging";
    case CombinationRule::kExplicit: return "explicit";
  }
  return "?";
}

namespace {
void fill_self_weights(Eigen::MatrixXd& L) {
  // Self weight = 1 - sum of the neighbour weights of the column, summed in ascending order.
  for (Eigen::Index k = 0; k < L.cols(); ++k) {
    double s = 0.0;
    for (Eigen::Index n = 0; n < L.rows(); ++n)
      if (n != k) s += L(n, k);
    L(k, k) = 1.0 - s;
  }
}
}  // namespace

Eigen::MatrixXd combination_matrix(const Graph& g, CombinationRule rule) {
  const int K = g.num_agents;
  Eigen::MatrixXd L = Eigen::MatrixXd::Zero(K, K);
  int max_deg = 0;
  for (int k = 0; k < K; ++k) max_deg = std::max(max_deg, g.degree(k));
  for (int k = 0; k < K; ++k)
    for (int n : g.neighbours[static_cast<std::size_t>(k)]) {
      double w = 0.0;
      switch (rule) {
        case CombinationRule::kMetropolis: w = 1.0 / (1.0 + std::max(g.degree(k), g.degree(n))); break;
        case CombinationRule::kLaplacian: w = 1.0 / (1.0 + max_deg); break;
        case CombinationRule::kMaximumDegree: w = 1.0 / K; break;
        // Column k holds the weights agent k applies: averaging over its own neighbourhood.
        case CombinationRule::kAveraging: w = 1.0 / (1.0 + g.degree(k)); break;
        case CombinationRule::kExplicit: throw InvalidArgument("explicit weights need combination_matrix_from_weights");
      }
      L(n, k) = w;
    }
  if (rule == CombinationRule::kAveraging) {
    for (int k = 0; k < K; ++k) L(k, k) = 1.0 / (1.0 + g.degree(k));
  } else {
    fill_self_weights(L);
  }
  return L;
}

Eigen::MatrixXd combination_matrix_from_weights(const Graph& g, const std::vector<std::pair<int, int>>& edges,
                                                const std::vector<double>& weights) {
  if (edges.size() != weights.size())
    throw TopologyError("explicit weights: " + std::to_string(weights.size()) + " weights for " +
                        std::to_string(edges.size()) + " edges");
  Eigen::MatrixXd L = Eigen::MatrixXd::Zero(g.num_agents, g.num_agents);
  for (std::size_t i = 0; i < edges.size(); ++i) {
    L(edges[i].first, edges[i].second) = weights[i];
    L(edges[i].second, edges[i].first) = weights[i];
  }
  fill_self_weights(L);
  return L;
}

Validation validate_combination_matrix(const Graph& g, const Eigen::MatrixXd& L, bool require_exact_diffusion,
                                       double tol) {
  const int K = g.num_agents;
  std::ostringstream os;
  os.precision(17);
  auto fail = [&](const std::string& s) { return Validation{s}; };
  if (L.rows() != K || L.cols() != K)
    return fail("combination matrix is " + std::to_string(L.rows()) + "x" + std::to_string(L.cols()) +
                " but the graph has " + std::to_string(K) + " agents");
  if (!L.allFinite()) return fail("combination matrix has a non-finite entry");
  std::vector<std::set<int>> nb(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k) nb[static_cast<std::size_t>(k)] = {g.neighbours[static_cast<std::size_t>(k)].begin(), g.neighbours[static_cast<std::size_t>(k)].end()};
  for (int a = 0; a < K; ++a)
    for (int b = 0; b < K; ++b) {
      const double w = L(a, b);
      if (w < 0.0) {
        os << "combination weight l[" << a << "][" << b << "] = " << w << " is negative";
        return fail(os.str());
      }
      if (a != b && w != 0.0 && !nb[static_cast<std::size_t>(a)].count(b)) {
        os << "combination weight l[" << a << "][" << b << "] = " << w << " links agents that are not neighbours";
        return fail(os.str());
      }
      if (a != b && w == 0.0 && nb[static_cast<std::size_t>(a)].count(b)) {
        os << "combination weight l[" << a << "][" << b << "] is 0 on an edge of the graph";
        return fail(os.str());
      }
    }
  for (int a = 0; a < K; ++a)
    for (int b = a + 1; b < K; ++b)
      if (std::abs(L(a, b) - L(b, a)) > tol) {
        os << "combination matrix is not symmetric: l[" << a << "][" << b << "] = " << L(a, b) << " but l[" << b
           << "][" << a << "] = " << L(b, a);
        return fail(os.str());
      }
  for (int k = 0; k < K; ++k) {
    const double rs = L.row(k).sum(), cs = L.col(k).sum();
    if (std::abs(rs - 1.0) > tol || std::abs(cs - 1.0) > tol) {
      os << "combination matrix is not doubly stochastic: row " << k << " sums to " << rs << ", column " << k
         << " to " << cs;
      return fail(os.str());
    }
  }
  if (!g.connected()) return fail("graph is not connected");
  if (require_exact_diffusion) {
    const Eigen::MatrixXd Abar = 0.5 * (Eigen::MatrixXd::Identity(K, K) + L);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (Abar + Abar.transpose()), Eigen::EigenvaluesOnly);
    const double lmin = es.eigenvalues().minCoeff();
    if (!(lmin > 1e-12)) {
      os << "(I+L)/2 is not positive definite (smallest eigenvalue " << lmin
         << "): exact diffusion needs every eigenvalue of L above -1";
      return fail(os.str());
    }
  }
  bool self_loop = false;
  for (int k = 0; k < K; ++k) self_loop = self_loop || L(k, k) > 0.0;
  if (!self_loop) return fail("no agent has a positive self weight (Assumption 2 needs at least one self-loop)");
  return {};
}

std::vector<int> CombineWeights::neighbours() const {
  std::vector<int> out;
  for (int id : ids)
    if (id != self) out.push_back(id);
  return out;
}

CombineWeights combine_weights(const Graph& g, const Eigen::MatrixXd& L, int k, bool exact_diffusion) {
  ensure(k >= 0 && k < g.num_agents, "combine_weights: agent " + std::to_string(k) + " outside [0, K)");
  CombineWeights w;
  w.self = k;
  std::vector<int> ids = g.neighbours[static_cast<std::size_t>(k)];
  ids.push_back(k);
  std::sort(ids.begin(), ids.end());
  for (int n : ids) {
    const double l = L(n, k);
    w.ids.push_back(n);
    w.weights.push_back(exact_diffusion ? (n == k ? 0.5 * (1.0 + l) : 0.5 * l) : l);
  }
  return w;
}

}  // namespace fdpe::core
