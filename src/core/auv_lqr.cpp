#include "fdpe/core/auv_lqr.hpp"

#include <algorithm>
#include <cmath>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/rng.hpp"

namespace fdpe::core {

namespace {
constexpr double kPi = 3.14159265358979323846;

Eigen::RowVector2d gain_row(double p, double d) {
  // a = p (y_d - y) + d z = -K s + p y_d with K = [p, -d].
  return Eigen::RowVector2d(p, -d);
}
}  // namespace

double auv_dare_residual(const AuvParams& prm, const LqrSolution& lqr, const Eigen::Matrix2d& P) {
  const double sg = std::sqrt(prm.gamma);
  const Eigen::Matrix2d A = sg * lqr.E;
  const Eigen::Vector2d B = sg * lqr.b;
  const double S = lqr.R + B.dot(P * B);
  const Eigen::Matrix2d rhs = lqr.Q + A.transpose() * P * A - (A.transpose() * P * B) * (B.transpose() * P * A) / S;
  return (rhs - P).cwiseAbs().maxCoeff();
}

Eigen::Matrix2d auv_policy_value(const AuvParams& prm, const LqrSolution& lqr, double p, double d) {
  const Eigen::RowVector2d K = gain_row(p, d);
  const Eigen::Matrix2d F = lqr.E - lqr.b * K;  // closed loop
  // W = -Q - K^T R K + gamma F^T W F  <=>  (I - gamma F^T (x) F^T) vec(W) = vec(-Q - K^T R K).
  Eigen::Matrix4d Mk;
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j)
      for (int k = 0; k < 2; ++k)
        for (int l = 0; l < 2; ++l) Mk(2 * j + i, 2 * l + k) = F(k, i) * F(l, j);  // (F^T W F)_{ij}
  const Eigen::Matrix2d rhs = -lqr.Q - K.transpose() * lqr.R * K;
  Eigen::Vector4d v(rhs(0, 0), rhs(1, 0), rhs(0, 1), rhs(1, 1));
  const Eigen::Vector4d w = (Eigen::Matrix4d::Identity() - prm.gamma * Mk).fullPivLu().solve(v);
  Eigen::Matrix2d W;
  W << w(0), w(2), w(1), w(3);
  return 0.5 * (W + W.transpose());
}

LqrSolution solve_auv_lqr(const AuvParams& prm) {
  LqrSolution s;
  const double den = prm.I_z - prm.N_rdot;
  s.E << 1.0, prm.T, 0.0, 1.0 + prm.T * prm.N_r / den;
  s.b << 0.0, prm.T / den;
  s.Q << prm.q_heading, 0.0, 0.0, 0.0;
  s.R = prm.r_action;
  const double sg = std::sqrt(prm.gamma);
  const Eigen::Matrix2d A = sg * s.E;
  const Eigen::Vector2d B = sg * s.b;
  Eigen::Matrix2d P = s.Q;
  bool converged = false;
  for (int it = 0; it < 200000; ++it) {
    const double S = s.R + B.dot(P * B);
    Eigen::Matrix2d Pn = s.Q + A.transpose() * P * A - (A.transpose() * P * B) * (B.transpose() * P * A) / S;
    Pn = 0.5 * (Pn + Pn.transpose());
    const double diff = (Pn - P).cwiseAbs().maxCoeff();
    P = Pn;
    if (diff <= 1e-14 * std::max(1.0, P.cwiseAbs().maxCoeff())) {
      converged = true;
      break;
    }
  }
  ensure(converged && P.allFinite(), "the AUV DARE did not converge: check the scenario constants");
  s.P = P;
  const double S = s.R + B.dot(P * B);
  const Eigen::RowVector2d K = (B.transpose() * P * A) / S;  // a = -K s
  s.p = K(0);
  s.d = -K(1);
  const Eigen::Matrix2d F = s.E - s.b * K;
  const Eigen::EigenSolver<Eigen::Matrix2d> es(F);
  s.closed_loop_eigenvalue = es.eigenvalues()(0);
  if (s.closed_loop_eigenvalue.imag() < 0) s.closed_loop_eigenvalue = std::conj(s.closed_loop_eigenvalue);
  s.dare_residual = auv_dare_residual(prm, s, P);
  s.W = auv_policy_value(prm, s, s.p, s.d);
  const Eigen::RowVector2d Kr = gain_row(s.p, s.d);
  const Eigen::Matrix2d Fl = s.E - s.b * Kr;
  s.lyapunov_residual =
      (-s.Q - Kr.transpose() * s.R * Kr + prm.gamma * Fl.transpose() * s.W * Fl - s.W).cwiseAbs().maxCoeff();
  s.theta_o << s.W(0, 0), s.W(1, 1), 2.0 * s.W(0, 1);
  return s;
}

RawDataset generate_auv_dataset(const AuvParams& prm, const LqrSolution& lqr, std::uint64_t seed, int agent) {
  ensure(prm.samples > 0, "AUV scenario needs samples > 0");
  Rng rng = Rng::stream(seed, agent, StreamPurpose::kData);
  RawDataset ds;
  ds.agent = agent;
  ds.state_dim = 2;
  ds.action_dim = 1;
  const double pk = rng.normal(lqr.p, prm.gain_sigma);
  const double dk = rng.normal(lqr.d, prm.gain_sigma);
  ds.behaviour = {pk, dk};
  double y = rng.uniform(-prm.heading_range_deg, prm.heading_range_deg);
  double z = 0.0;
  const std::size_t N = static_cast<std::size_t>(prm.samples);
  ds.states.reserve(2 * N);
  ds.next_states.reserve(2 * N);
  ds.actions.reserve(N);
  ds.rewards.reserve(N);
  for (std::size_t t = 0; t < N; ++t) {
    const double ny = rng.normal(0.0, prm.noise_sigma);
    const double nz = rng.normal(0.0, prm.noise_sigma);
    const double a = pk * (prm.y_d - y + ny) + dk * (z + nz);
    const double r = -(prm.y_d - y) * (prm.y_d - y) - prm.r_action * a * a;
    const double yn = lqr.E(0, 0) * y + lqr.E(0, 1) * z + lqr.b(0) * a;
    const double zn = lqr.E(1, 0) * y + lqr.E(1, 1) * z + lqr.b(1) * a;
    ds.states.push_back(y);
    ds.states.push_back(z);
    ds.actions.push_back(a);
    ds.rewards.push_back(r);
    ds.next_states.push_back(yn);
    ds.next_states.push_back(zn);
    y = yn;
    z = zn;
  }
  return ds;
}

ImportanceMode parse_importance_mode(const std::string& s) {
  if (s == "on_policy") return ImportanceMode::kOnPolicy;
  if (s == "exact") return ImportanceMode::kExact;
  throw InvalidArgument("unknown importance mode '" + s + "' (expected on_policy or exact)");
}

namespace {
double log_normal_pdf(double x, double mean, double sd) {
  const double z = (x - mean) / sd;
  return -0.5 * z * z - std::log(sd) - 0.5 * std::log(2.0 * kPi);
}
}  // namespace

LocalDataset auv_features(const AuvParams& prm, const LqrSolution& lqr, const RawDataset& raw, ImportanceMode mode,
                          ImportanceDiagnostics* diag, double ess_warn_fraction) {
  raw.validate();
  const std::string who = "agent " + std::to_string(raw.agent) + ": ";
  ensure(raw.state_dim == 2 && raw.action_dim == 1, who + "AUV data needs state_dim 2 and action_dim 1");
  ensure(raw.behaviour.size() == 2, who + "AUV data needs 2 behaviour parameters (p_k, d_k)");
  const int N = raw.size();
  LocalDataset out;
  out.agent = raw.agent;
  out.M = 3;
  out.gamma = prm.gamma;
  out.x.resize(static_cast<std::size_t>(3 * N));
  out.x_next.resize(static_cast<std::size_t>(3 * N));
  out.r = raw.rewards;
  out.xi.assign(static_cast<std::size_t>(N), 1.0);
  auto feat = [&](double y, double z, double* f) {
    f[0] = (prm.y_d - y) * (prm.y_d - y);
    f[1] = z * z;
    f[2] = y * z;
  };
  for (int n = 0; n < N; ++n) {
    const std::size_t s = static_cast<std::size_t>(2 * n), o = static_cast<std::size_t>(3 * n);
    feat(raw.states[s], raw.states[s + 1], &out.x[o]);
    feat(raw.next_states[s], raw.next_states[s + 1], &out.x_next[o]);
  }
  ImportanceDiagnostics dg;
  dg.effective_sample_size = N;
  if (mode == ImportanceMode::kExact) {
    const double pk = raw.behaviour[0], dk = raw.behaviour[1];
    const double sd_pi = prm.noise_sigma * std::hypot(lqr.p, lqr.d);
    const double sd_b = prm.noise_sigma * std::hypot(pk, dk);
    std::vector<double> lx(static_cast<std::size_t>(N));
    for (int n = 0; n < N; ++n) {
      const double y = raw.states[static_cast<std::size_t>(2 * n)], z = raw.states[static_cast<std::size_t>(2 * n + 1)];
      const double a = raw.actions[static_cast<std::size_t>(n)];
      lx[static_cast<std::size_t>(n)] = log_normal_pdf(a, lqr.p * (prm.y_d - y) + lqr.d * z, sd_pi) -
                                        log_normal_pdf(a, pk * (prm.y_d - y) + dk * z, sd_b);
      // exp overflows above ~709: such a ratio carries no usable information, so say so.
      ensure(lx[static_cast<std::size_t>(n)] < 700.0,
             who + "importance weight overflows at sample " + std::to_string(n) + " (log xi = " +
                 std::to_string(lx[static_cast<std::size_t>(n)]) +
                 "): the behaviour policy is too far from the target; use scenario.importance: on_policy");
      out.xi[static_cast<std::size_t>(n)] = std::exp(lx[static_cast<std::size_t>(n)]);
    }
    dg.min_log_xi = *std::min_element(lx.begin(), lx.end());
    dg.max_log_xi = *std::max_element(lx.begin(), lx.end());
    // ESS = exp(2 LSE(l) - LSE(2 l)), stable for any range of log weights.
    double s1 = 0.0, s2 = 0.0;
    for (double l : lx) {
      s1 += std::exp(l - dg.max_log_xi);
      s2 += std::exp(2.0 * (l - dg.max_log_xi));
    }
    dg.effective_sample_size = s1 * s1 / s2;
  }
  dg.collapsed = dg.effective_sample_size < ess_warn_fraction * N;
  if (diag) *diag = dg;
  out.finalize();
  return out;
}

}  // namespace fdpe::core
