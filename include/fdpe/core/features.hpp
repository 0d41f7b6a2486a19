#pragma once
// Feature maps x = f(s) for logged data (scenario.kind: dataset; docs/datasets.md). Every
// parameter comes from the configuration and none is fitted on data, so that every agent of a
// swarm computes the same map from its own states. Pure computation: no I/O.
//
// Bits: quadratic, polynomial, tiles, one_hot and columns use only +, -, * and comparisons, so
// they are the same on every IEEE-754 host. rbf calls exp(): its bits (and so a swarm's) are
// identical across hosts only when they share the same C library (libm).
#include <cstdint>
#include <string>
#include <vector>

namespace fdpe::core {

/// The largest state dimension (and polynomial degree) a map takes: no map of more has M <= 512.
inline constexpr int kMaxStateDim = 512;

enum class FeatureKind { kQuadratic, kPolynomial, kRbf, kTiles, kOneHot, kColumns };
FeatureKind parse_feature_kind(const std::string& s);  ///< quadratic | polynomial | rbf | tiles | one_hot | columns
std::string to_string(FeatureKind k);

/// One axis of a grid: `count` points (rbf centres) or cells (tiles) spanning [low, high].
struct GridAxis {
  double low = 0.0;
  double high = 1.0;
  int count = 1;  ///< >= 1
};

/// The feature map. For a state s of state_dim entries:
///  - quadratic: [s_0^2, ..., s_{n-1}^2, s_0 s_1, s_0 s_2, ..., s_{n-2} s_{n-1}] (squares, then
///    the cross products in lexicographic order): n + n(n-1)/2 features. For the AUV's s = [y, z]
///    that is [y^2, z^2, y z], the paper's features with y_d = 0.
///  - polynomial: every monomial of total degree 1..degree (with cross terms), by degree and then
///    lexicographically in the variable indices (s_0, s_1, ..., s_0^2, s_0 s_1, ...), preceded by
///    the constant 1 when bias. Each monomial is the product of its factors from left to right.
///  - rbf: exp(-|s - c|^2 / (2 width^2)) for every centre c of the grid (one axis per state
///    dimension: `count` centres evenly from low to high, or (low + high) / 2 when count is 1),
///    the last axis varying fastest; then the constant 1 when bias.
///  - tiles: the one-hot indicator of the grid cell s falls in (one axis per dimension, `count`
///    equal cells over [low, high]; a value below low counts in the first cell, one at or above
///    high in the last), the last axis varying fastest.
///  - one_hot: state_dim 1, s an integer in 0..states-1, x = e_s.
///  - columns: x and x' are precomputed in the data (M = columns).
struct FeatureSpec {
  FeatureKind kind = FeatureKind::kQuadratic;
  int state_dim = 0;            ///< n, the dimension of s (1 for one_hot; unused for columns)
  int degree = 2;               ///< polynomial: >= 1
  bool bias = false;            ///< polynomial, rbf: a constant feature 1
  std::vector<GridAxis> grid;   ///< rbf, tiles: one axis per state dimension
  double width = 1.0;           ///< rbf: > 0, in the state's units
  int states = 0;               ///< one_hot: S >= 1
  int columns = 0;              ///< columns: M >= 1
};

/// The number of features M of the map. Throws InvalidArgument naming the first bad parameter
/// (as "features.<field> ...") when the spec is invalid, or when M exceeds max_features.
int feature_dim(const FeatureSpec& spec, int max_features);

/// x = f(s): s has spec.state_dim entries, x feature_dim(spec) entries. REQUIRES a valid spec and
/// kind != kColumns. Returns false (and leaves x unspecified) when s is not a state of the map:
/// one_hot and s not an integer in 0..states-1.
bool compute_features(const FeatureSpec& spec, const double* s, double* x);

/// The monomials of the polynomial map, as lists of variable indices (for docs and checks).
std::vector<std::vector<int>> polynomial_monomials(int state_dim, int degree);

}  // namespace fdpe::core
