#pragma once
// The regularised MSPBE saddle-point problem (paper eqs. 16, 22, 26, 35, 36; ALGORITHM-NOTES).
//
// Per transition n of agent k, with features x_n, x'_n, reward r_n and importance weight xi_n:
//   A_n = xi_n x_n (x_n - gamma x'_n)^T,  b_n = xi_n x_n r_n,  C_n = x_n x_n^T,
//   U_n = I or C_n.
// Network estimates: A = sum_k tau_k mean_n A_{k,n} (likewise b, C, U).
// Stacked per-sample gradient (eq. 35), psi = [theta; omega]:
//   beta_n(psi) = [ eta U_n (theta - theta_prior) - A_n^T omega ; A_n theta - b_n + C_n omega ].
// Every A_n and C_n is rank one, so beta_n costs O(M); no M x M matrix is formed on the hot path.
#include <Eigen/Dense>
#include <cstdint>
#include <string>
#include <vector>

namespace fdpe::core {

/// Raw experience of one agent: N transitions (s, a, r, s') plus the behaviour policy's
/// parameters. This is what the data generator sends; features are built from it locally.
struct RawDataset {
  int agent = 0;
  int state_dim = 0;
  int action_dim = 0;
  std::vector<double> behaviour;    ///< behaviour-policy parameters (AUV: {p_k, d_k})
  std::vector<double> states;       ///< N x state_dim, row-major
  std::vector<double> actions;      ///< N x action_dim
  std::vector<double> rewards;      ///< N
  std::vector<double> next_states;  ///< N x state_dim
  int size() const { return static_cast<int>(rewards.size()); }
  /// Throws InvalidArgument naming the first inconsistent or non-finite field.
  void validate() const;
};

/// An agent's dataset in feature space, ready for the algorithms.
struct LocalDataset {
  int agent = 0;
  int M = 0;                  ///< feature dimension
  double gamma = 0.0;         ///< discount factor
  std::vector<double> x;      ///< N x M features of s_n
  std::vector<double> x_next; ///< N x M features of s'_n
  std::vector<double> r;      ///< N rewards
  std::vector<double> xi;     ///< N importance weights
  /// N x M, d_n = x_n - gamma x'_n (precomputed by finalize()).
  std::vector<double> d;
  /// Per-sample layout built by finalize(): per sample [x_n (M), d_n (M), xi_n, r_n], stride 2M+2
  /// (one 64-byte cache line per sample for M = 3); the per-sample kernels read it.
  std::vector<double> packed;
  /// The algorithms' hot-path layout, also built by finalize(): per sample the pairs
  /// (x_n,i, x_n,i) for each i, (d_n,i, d_n,i) for each i, (xi_n, xi_n), (xi_n r_n, 0), so that
  /// each pair loads straight into both lanes of a 16-byte register; stride 2 * stride().
  std::vector<double> paired;
  int stride() const { return 2 * M + 2; }
  int size() const { return static_cast<int>(r.size()); }
  /// Recomputes d and checks sizes and finiteness; throws InvalidArgument.
  void finalize();
};

/// How an agent's N samples split into the J minibatches of an epoch. J is the same for every
/// agent (an epoch is J rounds of the network), N need not be: the first N mod J minibatches hold
/// floor(N/J) + 1 samples, the others floor(N/J), in sample order. Every sample of a minibatch
/// weighs 1 / mean_size() = J / N in its gradient estimate (sample-weighted), so that the J
/// estimates of an epoch sum to J times the agent's mean, whatever the sizes. When J divides N
/// this is the paper's fixed B = N / J, bit for bit (1 / mean_size() is then 1 / B exactly).
struct Minibatches {
  int N = 0, J = 0;
  int base = 0;   ///< floor(N / J)
  int extra = 0;  ///< N mod J: the minibatches with one sample more
  Minibatches() = default;
  /// REQUIRES 1 <= J <= N; throws InvalidArgument otherwise.
  Minibatches(int N, int J);
  int first(int j) const { return j * base + (j < extra ? j : extra); }
  int size(int j) const { return base + (j < extra ? 1 : 0); }
  double mean_size() const { return static_cast<double>(N) / static_cast<double>(J); }
};

enum class Regulariser { kIdentity, kC };  ///< U = I or U = C
Regulariser parse_regulariser(const std::string& s);  ///< "identity" | "C"

/// The network problem's constants shared by every agent.
struct ProblemSpec {
  double eta = 1e-4;
  Regulariser U = Regulariser::kIdentity;
  Eigen::VectorXd theta_prior;  ///< size M (zeros by default)
};

/// Dense estimates (for closed forms, never for the iterations).
struct Estimates {
  Eigen::MatrixXd A, C, U;
  Eigen::VectorXd b;
  double weight = 0.0;  ///< sum of tau_k that went into these (1 for a single agent's means)
};

/// mean_n of A_n, b_n, C_n and U_n over one agent's data.
Estimates local_estimates(const LocalDataset& data, Regulariser U);
/// sum_k tau_k * local estimate of agent k. tau.size() must equal datasets.size().
Estimates network_estimates(const std::vector<LocalDataset>& datasets, const std::vector<double>& tau,
                            Regulariser U);

/// The saddle point of eq. 36, computed in extended precision and rounded to double:
///   theta = (A^T C^-1 A + eta U)^-1 (eta U theta_prior + A^T C^-1 b),  omega = C^-1 (b - A theta).
struct SaddlePoint {
  Eigen::VectorXd theta, omega;
};
SaddlePoint solve_saddle_point(const Estimates& est, double eta, const Eigen::VectorXd& theta_prior);

/// The same with C's pseudo-inverse, for a C that may be singular (an agent alone whose data
/// misses some features): theta = (A^T C^+ A + eta U)^-1 (eta U theta_prior + A^T C^+ b),
/// omega = C^+ (b - A theta). Where b - A theta lies in C's range (tile features: the rows of a
/// feature no sample has are zero) this is where the iterations go from omega = 0: omega never
/// leaves C's range. H = A^T C^+ A + eta U is solved the same way (minimum norm), for U = C with
/// a feature the data neither visits nor reaches. Equals solve_saddle_point for invertible C, H.
SaddlePoint solve_saddle_point_pinv(const Estimates& est, double eta, const Eigen::VectorXd& theta_prior);

/// sum_n w beta_n(psi) over one agent's data (dense evaluation, for tests and checks).
Eigen::VectorXd full_gradient(const LocalDataset& data, const ProblemSpec& spec, const Eigen::VectorXd& psi);

/// Per-sample saddle function F_n (ALGORITHM-NOTES), for finite-difference checks.
double saddle_function(const LocalDataset& data, int n, const ProblemSpec& spec, const Eigen::VectorXd& theta,
                       const Eigen::VectorXd& omega);

namespace kernels {
/// out += beta_n(psi), rank-one form. psi and out have 2M entries.
void add_beta(const LocalDataset& data, int n, const ProblemSpec& spec, const double* psi, double* out);
/// out += G_n delta = beta_n(psi) - beta_n(psi') with delta = psi - psi'.
void add_beta_linear(const LocalDataset& data, int n, const ProblemSpec& spec, const double* delta, double* out);
}  // namespace kernels

}  // namespace fdpe::core
