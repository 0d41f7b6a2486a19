#pragma once
// Importance weights of logged data: xi = pi(a|s) / mu(a|s), always formed in log space as
// exp(log pi - log mu) (docs/datasets.md). The target policy pi comes from a column of the log or
// from the configuration, as one of two families. Pure computation: no I/O.
//
// Bits: log and exp come from the C library, so weights formed here are bit-identical across
// hosts only when they share the same libm. A log-ratio column needs exp only; a xi column,
// or on-policy data, needs neither.
#include <Eigen/Dense>
#include <string>

namespace fdpe::core {

/// Where an agent's importance weights come from (scenario.dataset.weights).
enum class WeightSource {
  kProbabilities,  ///< mu and pi per transition (pi from a column or from a TargetPolicy)
  kLogRatio,       ///< log(pi / mu) per transition
  kXi,             ///< xi itself per transition
  kOnPolicy,       ///< xi = 1
};
WeightSource parse_weight_source(const std::string& s);  ///< probabilities | log_ratio | xi | on_policy
std::string to_string(WeightSource w);

/// A target policy given in the configuration instead of a column of target probabilities.
///  - linear_gaussian: a ~ N(gain s + offset, covariance), for continuous actions; the
///    covariance must be positive definite (a deterministic target over continuous actions has no
///    density, so no ratio to a behaviour density exists).
///  - tabular: pi(a|s) = probabilities(s, a) for a discrete state s in 0..S-1 and a discrete
///    action a in 0..A-1; every row sums to 1.
struct TargetPolicy {
  enum class Kind { kNone, kLinearGaussian, kTabular };
  Kind kind = Kind::kNone;
  Eigen::MatrixXd gain;           ///< action_dim x state_dim
  Eigen::VectorXd offset;         ///< action_dim
  Eigen::MatrixXd covariance;     ///< action_dim x action_dim
  Eigen::MatrixXd probabilities;  ///< S x A
};
std::string to_string(TargetPolicy::Kind k);  ///< none | linear_gaussian | tabular

/// log pi(a|s) of a TargetPolicy, prepared once (the covariance's Cholesky factor and the log
/// normaliser). Throws InvalidArgument naming the field ("target_policy.covariance ...") for a
/// policy whose shapes disagree with the state and action dimensions, a covariance that is not
/// positive definite, or a table whose entries are not probabilities or whose rows do not sum to 1.
class TargetLogDensity {
 public:
  TargetLogDensity(const TargetPolicy& policy, int state_dim, int action_dim);
  /// log pi(a|s); -infinity where pi(a|s) = 0 (a tabular zero). For tabular, s and a must be
  /// indices: *ok is set false (and NaN returned) when one is not an integer in range.
  double operator()(const double* s, const double* a, bool* ok) const;

 private:
  TargetPolicy p_;
  int sd_, ad_;
  Eigen::MatrixXd chol_;  ///< lower Cholesky factor of the covariance
  double log_norm_ = 0.0; ///< -(ad/2) log(2 pi) - sum log diag(chol)
};

}  // namespace fdpe::core
