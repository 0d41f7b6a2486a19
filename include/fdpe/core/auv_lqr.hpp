#pragma once
// The paper's scenario (section IV): one heading axis of an AUV under a noisy PD controller.
// Constants and modelling choices are fixed in ALGORITHM-NOTES.md and docs/algorithm.md.
#include <Eigen/Dense>
#include <complex>
#include <cstdint>

#include "fdpe/core/problem.hpp"

namespace fdpe::core {

/// Scenario constants. Defaults are the paper's.
struct AuvParams {
  double T = 0.1;        ///< sampling period [s]
  double N_r = -0.23;    ///< linear drag
  double I_z = 1.41;     ///< moment of inertia
  double N_rdot = -0.56; ///< added mass
  double q_heading = 1.0;  ///< Q = diag(q_heading, 0)
  double r_action = 0.01;  ///< R
  double gamma = 0.99;     ///< discount
  double y_d = 0.0;        ///< desired heading
  double gain_sigma = 0.1;   ///< std of the behaviour gains around (p*, d*)
  double noise_sigma = 0.05; ///< std of the observation noises n_y, n_z
  double heading_range_deg = 180.0;  ///< y_0 ~ U(-range, range), in degrees
  int samples = 60;          ///< N transitions per agent
};

/// Closed-form quantities of the discounted LQR (eqs. 43-45).
struct LqrSolution {
  Eigen::Matrix2d E;
  Eigen::Vector2d b;
  Eigen::Matrix2d Q;
  double R = 0.0;
  Eigen::Matrix2d P;        ///< DARE solution for (sqrt(gamma) E, sqrt(gamma) b)
  double p = 0.0, d = 0.0;  ///< optimal gains in a = p (y_d - y) + d z
  Eigen::Matrix2d W;        ///< value matrix of the optimal gains, from the Lyapunov eq. 43 (= -P)
  Eigen::Vector3d theta_o;  ///< [W11, W22, 2 W12]
  std::complex<double> closed_loop_eigenvalue;  ///< one of the conjugate pair of E - b K
  double dare_residual = 0.0;      ///< max-abs residual of the DARE at P
  double lyapunov_residual = 0.0;  ///< max-abs residual of eq. 43 at W
};

/// Solves the DARE by Riccati iteration to convergence, then the Lyapunov equation for W.
/// Throws InvalidArgument when the iteration does not converge.
LqrSolution solve_auv_lqr(const AuvParams& p);

/// Value matrix W of the linear policy a = p (y_d - y) + d z, from eq. 43 (Kronecker solve).
Eigen::Matrix2d auv_policy_value(const AuvParams& prm, const LqrSolution& lqr, double p, double d);

/// Residual (max-abs) of the DARE at P.
double auv_dare_residual(const AuvParams& prm, const LqrSolution& lqr, const Eigen::Matrix2d& P);

/// Agent k's raw trajectory: behaviour gains p_k ~ N(p*, sigma), d_k ~ N(d*, sigma),
/// y_0 ~ U(-range, range) degrees, z_0 = 0, then `samples` steps of
/// a = p_k (y_d - y + n_y) + d_k (z + n_z), r = -(y_d - y)^2 - R a^2. All draws come from the
/// stream (seed, k, kData) in that order, so any process regenerates the same bits.
RawDataset generate_auv_dataset(const AuvParams& prm, const LqrSolution& lqr, std::uint64_t seed, int agent);

/// How importance weights are computed.
enum class ImportanceMode {
  kOnPolicy,  ///< xi = 1 (the documented default: the exact ratio is degenerate here)
  kExact,     ///< xi = pi(a|s)/phi_k(a|s) of the Gaussian action laws, computed in log space
};
ImportanceMode parse_importance_mode(const std::string& s);  ///< "on_policy" | "exact"

/// Diagnostics of the importance weights of one agent.
struct ImportanceDiagnostics {
  double min_log_xi = 0.0, max_log_xi = 0.0;
  double effective_sample_size = 0.0;  ///< (sum xi)^2 / sum xi^2, computed in log space
  bool collapsed = false;              ///< ESS below ess_warn_fraction * N
};

/// Features x = [(y_d - y)^2, z^2, y z] of s and s', and xi, from a raw AUV dataset.
/// Throws InvalidArgument on a malformed dataset (sizes, non-finite values).
LocalDataset auv_features(const AuvParams& prm, const LqrSolution& lqr, const RawDataset& raw, ImportanceMode mode,
                          ImportanceDiagnostics* diag = nullptr, double ess_warn_fraction = 0.1);

}  // namespace fdpe::core
