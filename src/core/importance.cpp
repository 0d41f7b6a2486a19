#include "fdpe/core/importance.hpp"

#include <cmath>
#include <cstdio>
#include <limits>

#include "fdpe/core/errors.hpp"

namespace fdpe::core {

WeightSource parse_weight_source(const std::string& s) {
  if (s == "probabilities") return WeightSource::kProbabilities;
  if (s == "log_ratio") return WeightSource::kLogRatio;
  if (s == "xi") return WeightSource::kXi;
  if (s == "on_policy") return WeightSource::kOnPolicy;
  throw InvalidArgument("unknown weight source '" + s + "' (expected probabilities, log_ratio, xi or on_policy)");
}

std::string to_string(WeightSource w) {
  switch (w) {
    case WeightSource::kProbabilities: return "probabilities";
    case WeightSource::kLogRatio: return "log_ratio";
    case WeightSource::kXi: return "xi";
    case WeightSource::kOnPolicy: return "on_policy";
  }
  return "?";
}

std::string to_string(TargetPolicy::Kind k) {
  switch (k) {
    case TargetPolicy::Kind::kNone: return "none";
    case TargetPolicy::Kind::kLinearGaussian: return "linear_gaussian";
    case TargetPolicy::Kind::kTabular: return "tabular";
  }
  return "?";
}

namespace {
std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}
std::string dims(Eigen::Index r, Eigen::Index c) { return std::to_string(r) + " x " + std::to_string(c); }
}  // namespace

TargetLogDensity::TargetLogDensity(const TargetPolicy& p, int state_dim, int action_dim)
    : p_(p), sd_(state_dim), ad_(action_dim) {
  const std::string at = "target_policy.";
  if (p.kind == TargetPolicy::Kind::kLinearGaussian) {
    if (p.gain.rows() != ad_ || p.gain.cols() != sd_)
      throw InvalidArgument(at + "gain must be action_dim x state_dim = " + dims(ad_, sd_) + ", got " +
                            dims(p.gain.rows(), p.gain.cols()));
    if (p.offset.size() != ad_)
      throw InvalidArgument(at + "offset must have action_dim = " + std::to_string(ad_) + " entries, got " +
                            std::to_string(p.offset.size()));
    if (p.covariance.rows() != ad_ || p.covariance.cols() != ad_)
      throw InvalidArgument(at + "covariance must be action_dim x action_dim = " + dims(ad_, ad_) + ", got " +
                            dims(p.covariance.rows(), p.covariance.cols()));
    if (!p.gain.allFinite() || !p.offset.allFinite() || !p.covariance.allFinite())
      throw InvalidArgument(at + "has a non-finite entry");
    if (!(p.covariance - p.covariance.transpose()).isZero(0.0))
      throw InvalidArgument(at + "covariance must be symmetric");
    const Eigen::LLT<Eigen::MatrixXd> llt(p.covariance);
    bool pd = llt.info() == Eigen::Success;
    if (pd) {
      chol_ = llt.matrixL();
      for (Eigen::Index i = 0; i < chol_.rows(); ++i) pd = pd && chol_(i, i) > 0.0;
    }
    if (!pd)
      throw InvalidArgument(at + "covariance must be positive definite: a deterministic target over continuous "
                                 "actions (a zero or singular covariance) has no density, so no importance ratio "
                                 "pi(a|s) / mu(a|s) exists; give the target some action noise, or evaluate from "
                                 "on-policy logs (scenario.dataset.weights: on_policy)");
    double logdet = 0.0;
    for (Eigen::Index i = 0; i < chol_.rows(); ++i) logdet += std::log(chol_(i, i));
    log_norm_ = -0.5 * ad_ * std::log(2.0 * M_PI) - logdet;
  } else if (p.kind == TargetPolicy::Kind::kTabular) {
    if (sd_ != 1 || ad_ != 1)
      throw InvalidArgument(at + "tabular needs a discrete state and a discrete action (one column each), got "
                                 "state_dim " + std::to_string(sd_) + " and action_dim " + std::to_string(ad_));
    if (p.probabilities.rows() < 1 || p.probabilities.cols() < 1)
      throw InvalidArgument(at + "probabilities must be a non-empty S x A table");
    for (Eigen::Index s = 0; s < p.probabilities.rows(); ++s) {
      double sum = 0.0;
      for (Eigen::Index a = 0; a < p.probabilities.cols(); ++a) {
        const double v = p.probabilities(s, a);
        if (!(v >= 0.0 && v <= 1.0))
          throw InvalidArgument(at + "probabilities[" + std::to_string(s) + "][" + std::to_string(a) +
                                "] must be a probability in [0, 1], got " + num(v));
        sum += v;
      }
      if (!(std::abs(sum - 1.0) <= 1e-9))
        throw InvalidArgument(at + "probabilities[" + std::to_string(s) + "] must sum to 1, got " + num(sum));
    }
  } else {
    throw InvalidArgument(at + "kind must be linear_gaussian or tabular");
  }
}

double TargetLogDensity::operator()(const double* s, const double* a, bool* ok) const {
  *ok = true;
  if (p_.kind == TargetPolicy::Kind::kTabular) {
    const double si = s[0], ai = a[0];
    const auto S = static_cast<double>(p_.probabilities.rows()), A = static_cast<double>(p_.probabilities.cols());
    if (!(si >= 0.0 && si < S && si == std::floor(si) && ai >= 0.0 && ai < A && ai == std::floor(ai))) {
      *ok = false;
      return std::numeric_limits<double>::quiet_NaN();
    }
    const double pr = p_.probabilities(static_cast<Eigen::Index>(si), static_cast<Eigen::Index>(ai));
    return pr > 0.0 ? std::log(pr) : -std::numeric_limits<double>::infinity();
  }
  // z = L^-1 (a - gain s - offset), by forward substitution; log pi = log_norm - |z|^2 / 2.
  double q = 0.0;
  double z[64];
  Eigen::VectorXd heap;
  double* zz = z;
  if (ad_ > 64) {
    heap.resize(ad_);
    zz = heap.data();
  }
  for (int i = 0; i < ad_; ++i) {
    double r = a[i] - p_.offset(i);
    for (int j = 0; j < sd_; ++j) r -= p_.gain(i, j) * s[j];
    for (int j = 0; j < i; ++j) r -= chol_(i, j) * zz[j];
    zz[i] = r / chol_(i, i);
    q += zz[i] * zz[i];
  }
  return log_norm_ - 0.5 * q;
}

}  // namespace fdpe::core
