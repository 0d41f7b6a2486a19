#include "fdpe/core/step_rule.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/core/errors.hpp"

namespace fdpe::core {

namespace {

double lambda_max_sym(const Eigen::MatrixXd& S) {
  if (S.size() == 0) return 0.0;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(S, Eigen::EigenvaluesOnly);
  return std::max(0.0, es.eigenvalues()(es.eigenvalues().size() - 1));
}

Minibatches minibatches(const LocalDataset& data, int J, const char* what) {
  ensure(J >= 1 && J <= data.size(), std::string(what) + ": " + std::to_string(J) + " minibatches for " +
                                         std::to_string(data.size()) + " samples");
  return Minibatches(data.size(), J);
}

// A radius within this of 1 counts as stable: directions no sample moves (features an agent
// never sees) keep radius 1 exactly, up to rounding.
constexpr double kStableGrowth = 1.0 + 1e-9;

/// Whether the map e <- (I - S G_j) e over one epoch has spectral radius <= kStableGrowth, by
/// power iterations: the product of the norm ratios over the second half (once the start
/// vector's other components have faded) against kStableGrowth to that power. Only +, *, / and
/// sqrt (no libm transcendental); an overflow to infinity is growth, an underflow
/// to 0 is decay, both correctly judged.
bool epoch_map_stable(const LocalDataset& d, const ProblemSpec& spec, const Minibatches& mb, double st, double so) {
  const int M = d.M, J = mb.J;
  std::vector<double> e(static_cast<std::size_t>(2 * M)), g(e.size());
  // A fixed start with every component nonzero; theta's part zero when theta is frozen (the
  // omega block's own map; otherwise the frozen theta would force omega without bound).
  for (std::size_t i = 0; i < e.size(); ++i)
    e[i] = (st == 0.0 && i < static_cast<std::size_t>(M)) ? 0.0 : 1.0 + static_cast<double>((7 * i) % 11) / 22.0;
  const double inv_B = 1.0 / mb.mean_size();  // the algorithms' sample weight, 1 / B when J divides N
  double growth = 1.0, bound = 1.0;
  const int P = kEdgePowerIterations;
  for (int p = 0; p < P; ++p) {
    for (int j = 0; j < J; ++j) {
      std::fill(g.begin(), g.end(), 0.0);
      for (int l = 0, first = mb.first(j); l < mb.size(j); ++l) kernels::add_beta_linear(d, first + l, spec, e.data(), g.data());
      for (int i = 0; i < M; ++i) e[static_cast<std::size_t>(i)] -= st * inv_B * g[static_cast<std::size_t>(i)];
      for (int i = M; i < 2 * M; ++i) e[static_cast<std::size_t>(i)] -= so * inv_B * g[static_cast<std::size_t>(i)];
    }
    double nrm = 0.0;
    for (double v : e) nrm += v * v;
    nrm = std::sqrt(nrm);
    if (!(nrm < std::numeric_limits<double>::infinity())) return false;  // infinite or NaN: it blew up
    if (nrm == 0.0) return true;
    for (double& v : e) v /= nrm;
    if (p >= P / 2) {
      growth *= nrm;
      bound *= kStableGrowth;
    }
  }
  return growth <= bound;
}

/// The largest s in [lo, hi] (log bisection) with stable(s); lo if none is.
template <typename Stable>
double edge(double lo, double hi, Stable stable) {
  for (int it = 0; it < kEdgeBisections; ++it) {
    const double mid = std::sqrt(lo * hi);
    if (stable(mid)) lo = mid;
    else hi = mid;
  }
  return lo;
}

}  // namespace

Curvature local_curvature(const LocalDataset& data, const ProblemSpec& spec, int iterations) {
  const Minibatches mb = minibatches(data, iterations, "local_curvature");
  const int M = data.M;
  // The minibatch means weigh each sample 1 / (N / J), as the algorithms do (1 / B when J divides N).
  const double w = mb.mean_size();
  Curvature out;
  for (int j = 0; j < mb.J; ++j) {
    const int B = mb.size(j);
    Eigen::MatrixXd X(B, M), D(B, M);
    Eigen::VectorXd xi(B);
    for (int l = 0; l < B; ++l) {
      const int n = mb.first(j) + l;
      for (int i = 0; i < M; ++i) {
        X(l, i) = data.x[static_cast<std::size_t>(n * M + i)];
        D(l, i) = data.d[static_cast<std::size_t>(n * M + i)];
      }
      xi(l) = data.xi[static_cast<std::size_t>(n)];
    }
    // C_j = X^T X / B has the nonzero eigenvalues of G = X X^T / B (B x B).
    const Eigen::MatrixXd G = X * X.transpose() / w;
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eg(G);
    const double c = std::max(0.0, eg.eigenvalues()(B - 1));
    // A_j^T C_j^+ A_j = D^T Xi P Xi D / B with P = G G^+, the projector on the range of X in R^B;
    // its nonzero eigenvalues are those of P Xi D D^T Xi P / B.
    const double tol = std::max(std::numeric_limits<double>::min(), c * w * 1e-13);
    Eigen::MatrixXd P = Eigen::MatrixXd::Zero(B, B);
    for (int l = 0; l < B; ++l)
      if (eg.eigenvalues()(l) > tol) P += eg.eigenvectors().col(l) * eg.eigenvectors().col(l).transpose();
    const Eigen::MatrixXd XiD = xi.asDiagonal() * D;
    const double schur = lambda_max_sym(P * (XiD * XiD.transpose()) * P) / w;
    const double u = spec.U == Regulariser::kIdentity ? 1.0 : c;
    out.omega = std::max(out.omega, c);
    out.theta = std::max(out.theta, schur + spec.eta * u);
  }
  return out;
}

BlockSteps local_step_edges(const LocalDataset& data, const ProblemSpec& spec, int iterations) {
  const Minibatches mb = minibatches(data, iterations, "local_step_edges");
  const Curvature cv = local_curvature(data, spec, iterations);
  constexpr double kBracket = 1024.0;  // 2^10 either side of 1 / curvature
  BlockSteps out{kNoEdge, kNoEdge};
  if (cv.omega > 0.0)
    out.omega = edge(1.0 / (kBracket * cv.omega), kBracket / cv.omega, [&](double s) {
      return epoch_map_stable(data, spec, mb, 0.0, s);
    });
  const double so = out.omega < kNoEdge ? kOmegaFraction * out.omega : 0.0;
  // theta: the larger of the epoch map's edge and 1 / curvature. With s_omega * lambda(C_j) <= 2,
  // a single step on minibatch j (a 2 x 2 saddle per direction: curvature c of omega, coupling a)
  // contracts for s_theta < c / a^2, which 1 / curvature bounds from below. The epoch map can
  // show more room (rare high-curvature minibatches, as the importance weights of finite_mdp
  // make) or less (a product of steps each contractive, as one agent's few large minibatches
  // make: B = 10 on the AUV), and the network was stable at the larger of the two in every
  // network we measured (docs/benchmarks.md).
  if (cv.theta > 0.0)
    out.theta = std::max(1.0 / cv.theta, edge(1.0 / (kBracket * cv.theta), kBracket / cv.theta, [&](double s) {
                           return epoch_map_stable(data, spec, mb, s, so);
                         }));
  return out;
}

BlockSteps min(const BlockSteps& a, const BlockSteps& b) {
  return {std::min(a.theta, b.theta), std::min(a.omega, b.omega)};
}

BlockSteps auto_steps(const BlockSteps& e, double q) {
  ensure(q > 0.0 && std::isfinite(q), "auto steps: q must be > 0");
  for (const auto& [v, block] : {std::pair{e.theta, "theta"}, std::pair{e.omega, "omega"}}) {
    ensure(std::isfinite(v) && v > 0.0, std::string("auto steps: the network's ") + block + " edge " +
                                             std::to_string(v) + " is not a positive number (a neighbour sent a bad value?)");
    ensure(v < kNoEdge, std::string("auto steps: no agent's data has curvature in the ") + block +
                            " block, so there is no step to derive (is every feature zero?)");
  }
  return {kThetaFraction * e.theta / q, kOmegaFraction * e.omega / q};
}

}  // namespace fdpe::core
