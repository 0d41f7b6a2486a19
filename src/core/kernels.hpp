#pragma once
// The numerical kernels. add_beta and add_beta_linear are the per-sample formulae (scalar, any M,
// on LocalDataset::packed). minibatch_sums is the algorithms' hot path: the same operations in
// the same order, so the same bits, on pairs of doubles (LocalDataset::paired) and templated on
// the feature dimension: FM > 0 fixes M at compile time, which lets the compiler unroll and keep
// every vector in registers; FM = 0 reads M at run time.
#include <cstring>
#include <utility>

#include "fdpe/core/problem.hpp"

namespace fdpe::core::detail {

template <int FM>
inline int dim_of(const LocalDataset& d) {
  return FM > 0 ? FM : d.M;
}

/// out += beta_n(psi).
inline void add_beta(const LocalDataset& data, int n, const ProblemSpec& spec, const double* psi, double* out) {
  const int M = data.M;
  const double* x = data.packed.data() + static_cast<std::size_t>(n) * static_cast<std::size_t>(data.stride());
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
inline void add_beta_linear(const LocalDataset& data, int n, const ProblemSpec& spec, const double* delta,
                            double* out) {
  const int M = data.M;
  const double* x = data.packed.data() + static_cast<std::size_t>(n) * static_cast<std::size_t>(data.stride());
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

/// Two doubles in one 16-byte register (a GCC/Clang vector type: SSE2 on x86-64, plain code
/// elsewhere). Its arithmetic is lane by lane IEEE, so each lane gets exactly the bits of the
/// scalar operation. may_alias: it reads and writes std::vector<double> storage.
typedef double f64x2 __attribute__((vector_size(16), may_alias));
// Pair-aligned double storage (LocalDataset::paired, scratch) comes from operator new.
static_assert(__STDCPP_DEFAULT_NEW_ALIGNMENT__ >= alignof(f64x2), "operator new must align pairs");

/// Doubles p[0], p[1] at any alignment (vectors from elsewhere, e.g. DDS samples).
inline f64x2 load_pair(const double* p) {
  f64x2 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline void store_pair(double* p, f64x2 v) { std::memcpy(p, &v, sizeof v); }
inline f64x2 splat(double a) { return f64x2{a, a}; }

/// f(i) for i = 0 .. n-1. With N > 0 (then n = N) the calls are expanded at compile time, so
/// every index is a constant and small local arrays indexed by it become registers; with N = 0
/// it is a plain loop.
template <typename F, std::size_t... I>
inline void expand_indices(F& f, std::index_sequence<I...>) {
  (f(static_cast<int>(I)), ...);
}
template <int N, typename F>
inline void for_each_index(int n, F&& f) {
  if constexpr (N > 0)
    expand_indices(f, std::make_index_sequence<N>{});
  else
    for (int i = 0; i < n; ++i) f(i);
}

/// Sums over the minibatch of samples [first, first + B) in two lanes, one pass over their data:
///   lane 0: full = sum_l beta_l(psi),   lane 1: lin = sum_l G_l delta   (delta only with kLinear;
///   without it lane 1 runs on zeros and is dropped).
/// Per lane these are exactly the operations of add_beta and add_beta_linear, in the same order,
/// each sum starting at 0 and adding the samples in ascending order: lane 1's extra term is the
/// "- xi r" of beta paired with "- 0", and a - 0 = a bit for bit. The per-minibatch constants
/// (eta (theta - prior), eta delta_theta for U = I; theta - prior for U = C) are the same
/// operation on the same operands for every sample, so they are formed once. U is a template
/// parameter to keep its branch out of the sample loop.
/// Vectors of 2M entries come as M pairs of consecutive entries: full2[p] = (full[2p],
/// full[2p+1]), likewise delta2 and lin2 (psi is plain). `work` is 5M pairs of scratch when
/// FM = 0 (with FM > 0 the stack holds it).
template <int FM, Regulariser U, bool kLinear>
inline void minibatch_sums(const LocalDataset& data, int first, int B, const ProblemSpec& spec, const double* psi,
                           const f64x2* delta2, f64x2* full2, f64x2* lin2, f64x2* work) {
  const int M = dim_of<FM>(data);
  const double* tp = spec.theta_prior.data();
  const double* theta = psi;
  const double* omega = psi + M;
  auto delta = [&](int i) { return kLinear ? delta2[i / 2][i % 2] : 0.0; };
  auto dth = [&](int m) { return delta(m); };
  auto dom = [&](int m) { return delta(M + m); };
  constexpr int kL = FM > 0 ? FM : 1;
  f64x2 to_l[kL], tt_l[kL], rg_l[kL], acc_l[2 * kL];
  f64x2* const to = FM > 0 ? to_l : work;           // (omega, delta_omega)
  f64x2* const tt = FM > 0 ? tt_l : work + M;       // (theta, delta_theta)
  f64x2* const rg = FM > 0 ? rg_l : work + 2 * M;   // regulariser operands
  f64x2* const acc = FM > 0 ? acc_l : work + 3 * M; // (full, lin) of each entry, 2M
  const f64x2 eta = splat(spec.eta);
  for_each_index<FM>(M, [&](int m) {
    to[m] = f64x2{omega[m], dom(m)};
    tt[m] = f64x2{theta[m], dth(m)};
    // (theta - prior, delta_theta - 0): the subtraction of 0 leaves delta_theta's bits.
    const f64x2 diff = tt[m] - f64x2{tp[m], 0.0};
    rg[m] = U == Regulariser::kIdentity ? eta * diff : diff;
    acc[m] = acc[M + m] = splat(0.0);
  });
  const int stride = 4 * M + 4;
  const double* s = data.paired.data() + static_cast<std::size_t>(first) * static_cast<std::size_t>(stride);
  for (int l = 0; l < B; ++l, s += stride) {
    const auto* x = reinterpret_cast<const f64x2*>(s);
    const f64x2* d = x + M;
    const f64x2 xi = d[M];
    const f64x2 xr = d[M + 1];  // (xi r, 0)
    f64x2 xw = splat(0.0), dt = splat(0.0);
    for_each_index<FM>(M, [&](int m) {
      xw += x[m] * to[m];
      dt += d[m] * tt[m];
    });
    const f64x2 cw = xi * xw;
    if (U == Regulariser::kIdentity) {
      for_each_index<FM>(M, [&](int m) { acc[m] += rg[m] - cw * d[m]; });
    } else {
      f64x2 xt = splat(0.0);
      for_each_index<FM>(M, [&](int m) { xt += x[m] * rg[m]; });
      const f64x2 c = eta * xt;
      for_each_index<FM>(M, [&](int m) { acc[m] += c * x[m] - cw * d[m]; });
    }
    const f64x2 sc = xi * dt - xr + xw;
    for_each_index<FM>(M, [&](int m) { acc[M + m] += sc * x[m]; });
  }
  for_each_index<FM>(M, [&](int p) {
    const f64x2 a = acc[2 * p], b = acc[2 * p + 1];
    full2[p] = f64x2{a[0], b[0]};
    if (kLinear) lin2[p] = f64x2{a[1], b[1]};
  });
}

/// (1/B) sum_l beta_l(psi) over the minibatch: minibatch_sums' lane 0 times 1/B, as pairs.
template <int FM, Regulariser U>
inline void minibatch_gradient(const LocalDataset& data, int first, int B, double invB, const ProblemSpec& spec,
                               const double* psi, f64x2* grad2, f64x2* work) {
  minibatch_sums<FM, U, false>(data, first, B, spec, psi, nullptr, grad2, nullptr, work);
  const f64x2 scale = splat(invB);
  for_each_index<FM>(dim_of<FM>(data), [&](int p) { grad2[p] *= scale; });
}

}  // namespace fdpe::core::detail
