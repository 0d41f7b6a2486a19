#pragma once
// Hot-path kernels, templated on the feature dimension (FM > 0 fixes M at compile time, FM = 0
// reads it at run time). Both instantiations perform the same floating-point operations in the
// same order, so they give the same bits; the fixed one only lets the compiler unroll.
#include "fdpe/core/problem.hpp"

namespace fdpe::core::detail {

template <int FM>
inline int dim_of(const LocalDataset& d) {
  return FM > 0 ? FM : d.M;
}

/// out += beta_n(psi).
template <int FM>
inline void add_beta(const LocalDataset& data, int n, const ProblemSpec& spec, const double* psi, double* out) {
  const int M = dim_of<FM>(data);
  const double* x = data.packed.data() + static_cast<std::size_t>(n) * static_cast<std::size_t>(2 * M + 2);
  const double* d = x + M;
  const double xi = d[M];
  const double r = d[M + 1];
  const double* theta = psi;
  const double* omega = psi + M;
  const double* tp = spec.theta_prior.data();
  double xw = 0.0, dt = 0.0;
  for (int m = 0; m < M; ++m) {
    xw += x[m] * omega[m];
    dt += d[m] * theta[m];
  }
  const double cw = xi * xw;
  if (spec.U == Regulariser::kIdentity) {
    for (int m = 0; m < M; ++m) out[m] += spec.eta * (theta[m] - tp[m]) - cw * d[m];
  } else {
    double xt = 0.0;
    for (int m = 0; m < M; ++m) xt += x[m] * (theta[m] - tp[m]);
    const double c = spec.eta * xt;
    for (int m = 0; m < M; ++m) out[m] += c * x[m] - cw * d[m];
  }
  const double s = xi * dt - xi * r + xw;
  for (int m = 0; m < M; ++m) out[M + m] += s * x[m];
}

/// out += G_n delta.
template <int FM>
inline void add_beta_linear(const LocalDataset& data, int n, const ProblemSpec& spec, const double* delta,
                            double* out) {
  const int M = dim_of<FM>(data);
  const double* x = data.packed.data() + static_cast<std::size_t>(n) * static_cast<std::size_t>(2 * M + 2);
  const double* d = x + M;
  const double xi = d[M];
  const double* dth = delta;
  const double* dom = delta + M;
  double xw = 0.0, dt = 0.0;
  for (int m = 0; m < M; ++m) {
    xw += x[m] * dom[m];
    dt += d[m] * dth[m];
  }
  const double cw = xi * xw;
  if (spec.U == Regulariser::kIdentity) {
    for (int m = 0; m < M; ++m) out[m] += spec.eta * dth[m] - cw * d[m];
  } else {
    double xt = 0.0;
    for (int m = 0; m < M; ++m) xt += x[m] * dth[m];
    const double c = spec.eta * xt;
    for (int m = 0; m < M; ++m) out[m] += c * x[m] - cw * d[m];
  }
  const double s = xi * dt + xw;
  for (int m = 0; m < M; ++m) out[M + m] += s * x[m];
}

/// Both at once for one sample (one pass over its data): full += beta_n(psi), lin += G_n delta.
/// Same operations, in the same order, as add_beta followed by add_beta_linear.
template <int FM>
inline void add_beta_and_linear(const LocalDataset& data, int n, const ProblemSpec& spec, const double* psi,
                                const double* delta, double* full, double* lin) {
  const int M = dim_of<FM>(data);
  const double* x = data.packed.data() + static_cast<std::size_t>(n) * static_cast<std::size_t>(2 * M + 2);
  const double* d = x + M;
  const double xi = d[M];
  const double r = d[M + 1];
  const double* theta = psi;
  const double* omega = psi + M;
  const double* dth = delta;
  const double* dom = delta + M;
  const double* tp = spec.theta_prior.data();
  double xw = 0.0, dt = 0.0, xw2 = 0.0, dt2 = 0.0;
  for (int m = 0; m < M; ++m) {
    xw += x[m] * omega[m];
    dt += d[m] * theta[m];
    xw2 += x[m] * dom[m];
    dt2 += d[m] * dth[m];
  }
  const double cw = xi * xw, cw2 = xi * xw2;
  if (spec.U == Regulariser::kIdentity) {
    for (int m = 0; m < M; ++m) {
      full[m] += spec.eta * (theta[m] - tp[m]) - cw * d[m];
      lin[m] += spec.eta * dth[m] - cw2 * d[m];
    }
  } else {
    double xt = 0.0, xt2 = 0.0;
    for (int m = 0; m < M; ++m) {
      xt += x[m] * (theta[m] - tp[m]);
      xt2 += x[m] * dth[m];
    }
    const double c = spec.eta * xt, c2 = spec.eta * xt2;
    for (int m = 0; m < M; ++m) {
      full[m] += c * x[m] - cw * d[m];
      lin[m] += c2 * x[m] - cw2 * d[m];
    }
  }
  const double s1 = xi * dt - xi * r + xw;
  const double s2 = xi * dt2 + xw2;
  for (int m = 0; m < M; ++m) {
    full[M + m] += s1 * x[m];
    lin[M + m] += s2 * x[m];
  }
}

}  // namespace fdpe::core::detail
