#include "fdpe/core/problem.hpp"

#include <cmath>

#include "fdpe/core/errors.hpp"
#include "kernels.hpp"

namespace fdpe::core {

Minibatches::Minibatches(int n, int j) : N(n), J(j) {
  if (!(j >= 1 && j <= n))
    throw InvalidArgument("an epoch of " + std::to_string(j) + " minibatches needs between 1 and N samples, and this agent has N = " +
                          std::to_string(n));
  base = n / j;
  extra = n % j;
}


namespace {
bool all_finite(const std::vector<double>& v) {
  for (double x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
std::string where(int agent) { return "agent " + std::to_string(agent) + ": "; }
}  // namespace

void RawDataset::validate() const {
  const std::size_t N = rewards.size();
  ensure(N > 0, where(agent) + "dataset has no transitions");
  ensure(state_dim > 0 && action_dim > 0, where(agent) + "state_dim and action_dim must be > 0");
  ensure(states.size() == N * static_cast<std::size_t>(state_dim),
         where(agent) + "states has " + std::to_string(states.size()) + " entries, expected " +
             std::to_string(N * static_cast<std::size_t>(state_dim)));
  ensure(next_states.size() == N * static_cast<std::size_t>(state_dim),
         where(agent) + "next_states has " + std::to_string(next_states.size()) + " entries, expected " +
             std::to_string(N * static_cast<std::size_t>(state_dim)));
  ensure(actions.size() == N * static_cast<std::size_t>(action_dim),
         where(agent) + "actions has " + std::to_string(actions.size()) + " entries, expected " +
             std::to_string(N * static_cast<std::size_t>(action_dim)));
  ensure(all_finite(states) && all_finite(next_states) && all_finite(actions) && all_finite(rewards) &&
             all_finite(behaviour),
         where(agent) + "dataset has a non-finite value");
}

void LocalDataset::finalize() {
  const std::size_t N = r.size(), m = static_cast<std::size_t>(M);
  ensure(M > 0 && N > 0, where(agent) + "feature dataset is empty");
  ensure(x.size() == N * m && x_next.size() == N * m && xi.size() == N,
         where(agent) + "feature dataset has inconsistent sizes");
  ensure(all_finite(x) && all_finite(x_next) && all_finite(r) && all_finite(xi),
         where(agent) + "feature dataset has a non-finite value");
  d.resize(N * m);
  for (std::size_t i = 0; i < N * m; ++i) d[i] = x[i] - gamma * x_next[i];
  ensure(all_finite(d), where(agent) + "feature dataset overflows in x - gamma x'");
  const std::size_t st = 2 * m + 2;
  packed.resize(N * st);
  for (std::size_t n = 0; n < N; ++n) {
    for (std::size_t i = 0; i < m; ++i) {
      packed[n * st + i] = x[n * m + i];
      packed[n * st + m + i] = d[n * m + i];
    }
    packed[n * st + 2 * m] = xi[n];
    packed[n * st + 2 * m + 1] = r[n];
  }
  // xi_n r_n is the product the gradient forms anyway (same operands, same bits); its partner is
  // +0 because the other lane computes a - 0 = a (see kernels.hpp).
  paired.resize(2 * N * st);
  bool wr_finite = true;
  for (std::size_t n = 0; n < N; ++n) {
    const double* src = &packed[n * st];
    double* dst = &paired[2 * n * st];
    for (std::size_t i = 0; i < 2 * m + 1; ++i) dst[2 * i] = dst[2 * i + 1] = src[i];
    dst[2 * (2 * m + 1)] = xi[n] * r[n];
    wr_finite = wr_finite && std::isfinite(dst[2 * (2 * m + 1)]);
    dst[2 * (2 * m + 1) + 1] = 0.0;
  }
  ensure(wr_finite, where(agent) + "feature dataset overflows in xi r");
}

Regulariser parse_regulariser(const std::string& s) {
  if (s == "identity" || s == "I") return Regulariser::kIdentity;
  if (s == "C") return Regulariser::kC;
  throw InvalidArgument("unknown regulariser U '" + s + "' (expected identity or C)");
}

Estimates local_estimates(const LocalDataset& data, Regulariser U) {
  const int M = data.M, N = data.size();
  using MatL = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
  using VecL = Eigen::Matrix<long double, Eigen::Dynamic, 1>;
  MatL A = MatL::Zero(M, M), C = MatL::Zero(M, M);
  VecL b = VecL::Zero(M);
  for (int n = 0; n < N; ++n) {
    const std::size_t o = static_cast<std::size_t>(n) * static_cast<std::size_t>(M);
    const long double xi = data.xi[static_cast<std::size_t>(n)];
    for (int i = 0; i < M; ++i) {
      const long double xn = data.x[o + static_cast<std::size_t>(i)];
      b(i) += xi * xn * static_cast<long double>(data.r[static_cast<std::size_t>(n)]);
      for (int j = 0; j < M; ++j) {
        const long double xj = data.x[o + static_cast<std::size_t>(j)];
        const long double dj = static_cast<long double>(data.x[o + static_cast<std::size_t>(j)]) -
                               static_cast<long double>(data.gamma) * data.x_next[o + static_cast<std::size_t>(j)];
        A(i, j) += xi * xn * dj;
        C(i, j) += xn * xj;
      }
    }
  }
  Estimates e;
  e.A = (A / N).cast<double>();
  e.b = (b / N).cast<double>();
  e.C = (C / N).cast<double>();
  e.U = U == Regulariser::kIdentity ? Eigen::MatrixXd::Identity(M, M) : e.C;
  e.weight = 1.0;
  return e;
}

Estimates network_estimates(const std::vector<LocalDataset>& datasets, const std::vector<double>& tau,
                            Regulariser U) {
  ensure(!datasets.empty() && datasets.size() == tau.size(), "network_estimates: one tau per dataset is required");
  const int M = datasets.front().M;
  Estimates net;
  net.A = Eigen::MatrixXd::Zero(M, M);
  net.C = Eigen::MatrixXd::Zero(M, M);
  net.U = Eigen::MatrixXd::Zero(M, M);
  net.b = Eigen::VectorXd::Zero(M);
  for (std::size_t k = 0; k < datasets.size(); ++k) {
    ensure(datasets[k].M == M, "network_estimates: agents disagree on the feature dimension");
    const Estimates e = local_estimates(datasets[k], U);
    net.A += tau[k] * e.A;
    net.b += tau[k] * e.b;
    net.C += tau[k] * e.C;
    net.U += tau[k] * e.U;
    net.weight += tau[k];
  }
  return net;
}

namespace {

using MatL = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
using VecL = Eigen::Matrix<long double, Eigen::Dynamic, 1>;

/// Eq. 36 in extended precision, given how to apply C^-1 (or C^+) and how to solve with H.
template <typename ApplyCInverse, typename SolveH>
SaddlePoint saddle_point(const Estimates& est, double eta, const Eigen::VectorXd& theta_prior, const char* who,
                         ApplyCInverse c_inv, SolveH solve_h) {
  const MatL A = est.A.cast<long double>(), U = est.U.cast<long double>();
  const VecL b = est.b.cast<long double>(), tp = theta_prior.cast<long double>();
  ensure(tp.size() == A.rows(), std::string(who) + ": theta_prior has the wrong size");
  const long double e = eta;
  const MatL H = A.transpose() * c_inv(A) + e * U;
  const VecL rhs = e * (U * tp) + A.transpose() * VecL(c_inv(b));
  const VecL theta = solve_h(H, rhs);
  const VecL omega = c_inv(VecL(b - A * theta));
  return {theta.cast<double>(), omega.cast<double>()};
}

}  // namespace

SaddlePoint solve_saddle_point(const Estimates& est, double eta, const Eigen::VectorXd& theta_prior) {
  const Eigen::FullPivLU<MatL> Clu(est.C.cast<long double>());
  ensure(Clu.isInvertible(), "solve_saddle_point: C is singular (not enough distinct samples)");
  return saddle_point(
      est, eta, theta_prior, "solve_saddle_point", [&](const MatL& x) -> MatL { return Clu.solve(x); },
      [](const MatL& H, const VecL& rhs) -> VecL { return Eigen::FullPivLU<MatL>(H).solve(rhs); });
}

SaddlePoint solve_saddle_point_pinv(const Estimates& est, double eta, const Eigen::VectorXd& theta_prior) {
  Eigen::CompleteOrthogonalDecomposition<MatL> cod(est.C.cast<long double>());
  cod.setThreshold(1e-12L);
  const MatL Cp = cod.pseudoInverse();
  // H too may be singular (U = C: a feature its data neither visits nor reaches): the
  // minimum-norm solution, which is where an iteration from zero stays in those directions.
  return saddle_point(
      est, eta, theta_prior, "solve_saddle_point_pinv", [&](const MatL& x) -> MatL { return Cp * x; },
      [](const MatL& H, const VecL& rhs) -> VecL {
        Eigen::CompleteOrthogonalDecomposition<MatL> hod(H);
        hod.setThreshold(1e-12L);
        return hod.solve(rhs);
      });
}

Eigen::VectorXd full_gradient(const LocalDataset& data, const ProblemSpec& spec, const Eigen::VectorXd& psi) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(2 * data.M);
  for (int n = 0; n < data.size(); ++n) kernels::add_beta(data, n, spec, psi.data(), out.data());
  return out / data.size();
}

double saddle_function(const LocalDataset& data, int n, const ProblemSpec& spec, const Eigen::VectorXd& theta,
                       const Eigen::VectorXd& omega) {
  const int M = data.M;
  const std::size_t o = static_cast<std::size_t>(n) * static_cast<std::size_t>(M);
  const Eigen::Map<const Eigen::VectorXd> x(&data.x[o], M), d(&data.d[o], M);
  const double xi = data.xi[static_cast<std::size_t>(n)], r = data.r[static_cast<std::size_t>(n)];
  const Eigen::VectorXd dt = theta - spec.theta_prior;
  const double reg = spec.U == Regulariser::kIdentity ? dt.squaredNorm() : std::pow(x.dot(dt), 2);
  const double Atheta_minus_b_dot_omega = xi * x.dot(omega) * d.dot(theta) - xi * r * x.dot(omega);
  return 0.5 * spec.eta * reg - Atheta_minus_b_dot_omega - 0.5 * std::pow(x.dot(omega), 2);
}

namespace kernels {

void add_beta(const LocalDataset& data, int n, const ProblemSpec& spec, const double* psi, double* out) {
  detail::add_beta(data, n, spec, psi, out);
}

void add_beta_linear(const LocalDataset& data, int n, const ProblemSpec& spec, const double* delta, double* out) {
  detail::add_beta_linear(data, n, spec, delta, out);
}

}  // namespace kernels
}  // namespace fdpe::core
