#include "fdpe/core/features.hpp"

#include <cmath>
#include <limits>

#include "fdpe/core/errors.hpp"

namespace fdpe::core {

FeatureKind parse_feature_kind(const std::string& s) {
  if (s == "quadratic") return FeatureKind::kQuadratic;
  if (s == "polynomial") return FeatureKind::kPolynomial;
  if (s == "rbf") return FeatureKind::kRbf;
  if (s == "tiles") return FeatureKind::kTiles;
  if (s == "one_hot") return FeatureKind::kOneHot;
  if (s == "columns") return FeatureKind::kColumns;
  throw InvalidArgument("unknown feature kind '" + s + "' (expected quadratic, polynomial, rbf, tiles, one_hot or columns)");
}

std::string to_string(FeatureKind k) {
  switch (k) {
    case FeatureKind::kQuadratic: return "quadratic";
    case FeatureKind::kPolynomial: return "polynomial";
    case FeatureKind::kRbf: return "rbf";
    case FeatureKind::kTiles: return "tiles";
    case FeatureKind::kOneHot: return "one_hot";
    case FeatureKind::kColumns: return "columns";
  }
  return "?";
}

std::vector<std::vector<int>> polynomial_monomials(int n, int degree) {
  std::vector<std::vector<int>> out;
  for (int d = 1; d <= degree; ++d) {
    // Non-decreasing index sequences of length d, in lexicographic order.
    std::vector<int> idx(static_cast<std::size_t>(d), 0);
    while (true) {
      out.push_back(idx);
      int p = d - 1;
      while (p >= 0 && idx[static_cast<std::size_t>(p)] == n - 1) --p;
      if (p < 0) break;
      const int v = idx[static_cast<std::size_t>(p)] + 1;
      for (int q = p; q < d; ++q) idx[static_cast<std::size_t>(q)] = v;
    }
  }
  return out;
}

namespace {

/// The number of monomials of total degree 1..degree in n variables, C(n + degree, degree) - 1,
/// or a value above `cap` when it is larger (no overflow).
long long monomial_count(int n, int degree, long long cap) {
  long long c = 1;  // C(n + d, d) built up over d
  for (int d = 1; d <= degree; ++d) {
    c = c * (n + d) / d;
    if (c - 1 > cap) return cap + 1;
  }
  return c - 1;
}

long long grid_cells(const std::vector<GridAxis>& grid, long long cap) {
  long long c = 1;
  for (const auto& a : grid) {
    c *= a.count;
    if (c > cap) return cap + 1;
  }
  return c;
}

void check_grid(const FeatureSpec& s, const char* kind) {
  if (s.grid.size() != static_cast<std::size_t>(s.state_dim))
    throw InvalidArgument(std::string("features.grid must have one axis per state dimension for ") + kind + " (" +
                          std::to_string(s.state_dim) + "), got " + std::to_string(s.grid.size()));
  for (std::size_t i = 0; i < s.grid.size(); ++i) {
    const auto& a = s.grid[i];
    const std::string at = "features.grid[" + std::to_string(i) + "]";
    if (a.count < 1) throw InvalidArgument(at + ".count must be >= 1, got " + std::to_string(a.count));
    if (!(std::isfinite(a.low) && std::isfinite(a.high) && a.low < a.high))
      throw InvalidArgument(at + " must have finite low < high");
  }
}

}  // namespace

int feature_dim(const FeatureSpec& s, int max_features) {
  const long long cap = max_features;
  long long M = 0;
  auto need_state = [&](int at_least) {
    if (s.state_dim > kMaxStateDim)
      throw InvalidArgument("features." + to_string(s.kind) + " takes states of dimension <= " + std::to_string(kMaxStateDim) +
                            ", got " + std::to_string(s.state_dim));
    if (s.state_dim < at_least)
      throw InvalidArgument("features." + to_string(s.kind) + " needs states of dimension >= " + std::to_string(at_least) +
                            ", got " + std::to_string(s.state_dim));
  };
  switch (s.kind) {
    case FeatureKind::kQuadratic:
      need_state(1);
      M = static_cast<long long>(s.state_dim) + static_cast<long long>(s.state_dim) * (s.state_dim - 1) / 2;
      break;
    case FeatureKind::kPolynomial:
      need_state(1);
      if (s.degree > kMaxStateDim) throw InvalidArgument("features.degree must be <= " + std::to_string(kMaxStateDim) + ", got " + std::to_string(s.degree));
      if (s.degree < 1) throw InvalidArgument("features.degree must be >= 1, got " + std::to_string(s.degree));
      M = monomial_count(s.state_dim, s.degree, cap) + (s.bias ? 1 : 0);
      break;
    case FeatureKind::kRbf:
      need_state(1);
      check_grid(s, "rbf");
      if (!(s.width > 0.0 && std::isfinite(s.width))) throw InvalidArgument("features.width must be > 0");
      M = grid_cells(s.grid, cap) + (s.bias ? 1 : 0);
      break;
    case FeatureKind::kTiles:
      need_state(1);
      check_grid(s, "tiles");
      M = grid_cells(s.grid, cap);
      break;
    case FeatureKind::kOneHot:
      if (s.state_dim != 1)
        throw InvalidArgument("features.one_hot needs a discrete state (one column holding 0..states-1), got " +
                              std::to_string(s.state_dim) + " state columns");
      if (s.states < 1) throw InvalidArgument("features.states must be >= 1, got " + std::to_string(s.states));
      M = s.states;
      break;
    case FeatureKind::kColumns:
      if (s.columns < 1) throw InvalidArgument("features.columns needs at least one x column");
      M = s.columns;
      break;
  }
  if (M > cap)
    throw InvalidArgument("features.kind " + to_string(s.kind) + " gives more than " + std::to_string(cap) +
                          " features here: a combine vector holds 2M <= " + std::to_string(2 * cap) + " values");
  return static_cast<int>(M);
}

bool compute_features(const FeatureSpec& s, const double* st, double* x) {
  const int n = s.state_dim;
  switch (s.kind) {
    case FeatureKind::kQuadratic: {
      int m = 0;
      for (int i = 0; i < n; ++i) x[m++] = st[i] * st[i];
      for (int i = 0; i < n; ++i)
        for (int j = i + 1; j < n; ++j) x[m++] = st[i] * st[j];
      return true;
    }
    case FeatureKind::kPolynomial: {
      int m = 0;
      if (s.bias) x[m++] = 1.0;
      // Degree by degree, lexicographically: the monomials of degree d extend those of degree
      // d - 1 whose last index is <= the new one; built by the same walk as polynomial_monomials.
      for (int d = 1; d <= s.degree; ++d) {
        int idx[kMaxStateDim];
        for (int q = 0; q < d; ++q) idx[q] = 0;
        while (true) {
          double v = st[idx[0]];
          for (int q = 1; q < d; ++q) v *= st[idx[q]];
          x[m++] = v;
          int p = d - 1;
          while (p >= 0 && idx[p] == n - 1) --p;
          if (p < 0) break;
          const int nv = idx[p] + 1;
          for (int q = p; q < d; ++q) idx[q] = nv;
        }
      }
      return true;
    }
    case FeatureKind::kRbf: {
      // Centres in row-major order over the axes; |s - c|^2 summed in axis order.
      const double inv = 1.0 / (2.0 * s.width * s.width);
      int cell[kMaxStateDim];
      for (int i = 0; i < n; ++i) cell[i] = 0;
      int m = 0;
      while (true) {
        double d2 = 0.0;
        for (int i = 0; i < n; ++i) {
          const GridAxis& a = s.grid[static_cast<std::size_t>(i)];
          const double c = a.count == 1 ? 0.5 * (a.low + a.high)
                                        : a.low + (a.high - a.low) * static_cast<double>(cell[i]) / (a.count - 1);
          const double e = st[i] - c;
          d2 += e * e;
        }
        x[m++] = std::exp(-d2 * inv);
        int p = n - 1;
        while (p >= 0 && ++cell[p] == s.grid[static_cast<std::size_t>(p)].count) cell[p--] = 0;
        if (p < 0) break;
      }
      if (s.bias) x[m++] = 1.0;
      return true;
    }
    case FeatureKind::kTiles: {
      long long index = 0, total = 1;
      for (int i = 0; i < n; ++i) {
        const GridAxis& a = s.grid[static_cast<std::size_t>(i)];
        if (std::isnan(st[i])) return false;
        int c = static_cast<int>(std::floor((st[i] - a.low) / (a.high - a.low) * a.count));
        if (!(st[i] >= a.low)) c = 0;
        if (c >= a.count) c = a.count - 1;
        index = index * a.count + c;
        total *= a.count;
      }
      for (long long m = 0; m < total; ++m) x[m] = 0.0;
      x[index] = 1.0;
      return true;
    }
    case FeatureKind::kOneHot: {
      const double v = st[0];
      if (!(v >= 0.0 && v < s.states) || v != std::floor(v)) return false;
      for (int m = 0; m < s.states; ++m) x[m] = 0.0;
      x[static_cast<int>(v)] = 1.0;
      return true;
    }
    case FeatureKind::kColumns: return false;
  }
  return false;
}

}  // namespace fdpe::core
