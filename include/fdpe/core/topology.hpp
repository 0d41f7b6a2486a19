#pragma once
// Graphs and combination matrices (paper section III-A, Assumption 2).
#include <Eigen/Dense>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace fdpe::core {

/// An undirected simple graph on agents 0..K-1. Neighbour lists exclude the agent itself and
/// are sorted ascending: every combine sums in that order, which is what makes the simulator
/// and the DDS swarm bit-identical.
struct Graph {
  int num_agents = 0;
  std::vector<std::vector<int>> neighbours;
  /// Positions in the unit square for generated graphs (empty for explicit ones); for plots.
  std::vector<std::pair<double, double>> positions;

  int degree(int k) const { return static_cast<int>(neighbours.at(static_cast<std::size_t>(k)).size()); }
  std::vector<std::pair<int, int>> edges() const;  ///< (a, b) with a < b, ascending.
  bool connected() const;
  /// The longest shortest path (hops), 0 for one agent. Throws InvalidArgument when not connected.
  int diameter() const;
};

/// Builds a graph from an explicit edge list. Throws TopologyError on a self-loop, a duplicate
/// edge or an id outside [0, K).
Graph graph_from_edges(int num_agents, const std::vector<std::pair<int, int>>& edges);

/// Random geometric graph: K points uniform in the unit square (stream (seed, -1, kTopology)),
/// an edge between points closer than radius; redrawn until connected. Throws TopologyError
/// naming K, the radius and the attempts when no connected draw is found in max_attempts.
Graph random_geometric_graph(int num_agents, double radius, std::uint64_t seed, int max_attempts);

enum class CombinationRule { kMetropolis, kLaplacian, kMaximumDegree, kAveraging, kExplicit };

/// Parses "metropolis", "laplacian", "max_degree", "averaging"; throws InvalidArgument otherwise.
CombinationRule parse_combination_rule(const std::string& name);
std::string to_string(CombinationRule rule);

/// The K x K combination matrix L with l_kn the weight agent k gives to agent n's vector.
///  - metropolis:  l_kn = 1/(1+max(d_k,d_n)) for neighbours, l_kk = 1 - sum.
///  - laplacian:   l_kn = 1/n_max for neighbours, n_max = 1 + max degree, l_kk = 1 - d_k/n_max.
///  - max_degree:  l_kn = 1/K for neighbours, l_kk = 1 - d_k/K.
///  - averaging:   l_kn = 1/(1+d_n) (column-stochastic, not symmetric).
Eigen::MatrixXd combination_matrix(const Graph& g, CombinationRule rule);

/// Explicit symmetric weights for listed edges; self weights are 1 - sum of the row.
Eigen::MatrixXd combination_matrix_from_weights(const Graph& g,
                                                const std::vector<std::pair<int, int>>& edges,
                                                const std::vector<double>& weights);

/// Result of validate_combination_matrix: ok() or the first violated property with its message.
struct Validation {
  std::string error;  ///< empty when valid
  bool ok() const { return error.empty(); }
};

/// Checks Assumption 2 for L on graph g: square K x K, finite, non-negative, zero exactly off the
/// graph, symmetric, doubly stochastic, connected, at least one positive self weight; and, when
/// require_exact_diffusion, that (I + L)/2 is positive definite. tol bounds the stochasticity and
/// symmetry residuals.
Validation validate_combination_matrix(const Graph& g, const Eigen::MatrixXd& L,
                                       bool require_exact_diffusion, double tol = 1e-12);

/// Per-agent view of a combination matrix: the weights an agent applies in its combine step,
/// in ascending agent id with the agent itself at its own place.
struct CombineWeights {
  int self = -1;
  std::vector<int> ids;        ///< ascending, includes self
  std::vector<double> weights; ///< weights[i] multiplies the vector of ids[i]
  std::vector<int> neighbours() const;  ///< ids without self
};

/// Weights of agent k in L (exact_diffusion=false) or in (I+L)/2 (exact_diffusion=true).
/// The latter is computed as 0.5*l_nk for n != k and 0.5*(1+l_kk) for n == k.
CombineWeights combine_weights(const Graph& g, const Eigen::MatrixXd& L, int k, bool exact_diffusion);

}  // namespace fdpe::core
