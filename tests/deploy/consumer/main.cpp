// Uses fdpe::core from an installed tree: a ring's Metropolis combination matrix and the AUV's
// LQR solution. Prints "fdpe-consumer: ok" and exits 0 when both check out.
#include <cmath>
#include <cstdio>

#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/topology.hpp"

int main() {
  using namespace fdpe::core;
  const Graph g = graph_from_edges(4, {{0, 1}, {1, 2}, {2, 3}, {3, 0}});
  const Eigen::MatrixXd A = combination_matrix(g, parse_combination_rule("metropolis"));
  const double column_sum_error = (A.colwise().sum().array() - 1.0).abs().maxCoeff();
  const AuvParams prm;
  const LqrSolution lqr = solve_auv_lqr(prm);
  const double residual = auv_dare_residual(prm, lqr, lqr.P);
  std::printf("fdpe-consumer: column sums within %.1e, DARE residual %.1e\n", column_sum_error, residual);
  const bool ok = column_sum_error < 1e-12 && std::isfinite(residual) && residual < 1e-6;
  std::printf("fdpe-consumer: %s\n", ok ? "ok" : "FAILED");
  return ok ? 0 : 1;
}
