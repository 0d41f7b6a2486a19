#include "fdpe/core/logged.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

#include "fdpe/core/finite_mdp.hpp"

namespace fdpe::core {

namespace {

/// A value in a message: ten digits tell a user which value it is.
std::string show(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

template <typename T>
void release(std::vector<T>& v) {
  std::vector<T>().swap(v);
}

void need(bool ok, const std::string& what) {
  if (!ok) throw InvalidArgument("the log has no " + what + " column (or it has the wrong length)");
}

void finite(double v, std::size_t n, const char* field) {
  if (!std::isfinite(v)) throw SampleError(n, field, "is not a finite number (got " + show(v) + ")");
}

/// A probability of the log: mu > 0 (pi >= 0), and <= 1 for discrete actions.
void probability(double v, std::size_t n, const char* field, bool discrete, bool behaviour) {
  finite(v, n, field);
  if (behaviour ? !(v > 0.0) : !(v >= 0.0))
    throw SampleError(n, field, std::string(behaviour ? "must be > 0" : "must be >= 0") + " (got " + show(v) + ")");
  if (discrete && v > 1.0)
    throw SampleError(n, field,
                      "is a probability above 1 (got " + show(v) +
                          "); if the actions are continuous and these are densities, set scenario.dataset.actions: continuous");
}

/// Every product the gradient forms from one sample (x x', x d', xi x d', xi r x, with
/// d = x - gamma x') must be finite: a row whose features are finite but whose products overflow
/// would turn the estimate into inf or NaN with nothing to say which row it was.
void check_magnitudes(const LocalDataset& out, bool columns) {
  const std::size_t N = out.r.size(), m = static_cast<std::size_t>(out.M);
  const char* s_field = columns ? "x" : "state";
  const char* s_next_field = columns ? "x_next" : "next_state";
  for (std::size_t n = 0; n < N; ++n) {
    double ax = 0.0, ad = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      const double x = out.x[n * m + i], xn = out.x_next[n * m + i];
      if (!std::isfinite(x)) throw SampleError(n, s_field, "gives a feature that overflows (" + show(x) + ")");
      if (!std::isfinite(xn)) throw SampleError(n, s_next_field, "gives a feature that overflows (" + show(xn) + ")");
      ax = std::max(ax, std::fabs(x));
      ad = std::max(ad, std::fabs(x - out.gamma * xn));
    }
    const double w = std::max(1.0, out.xi[n]), big = std::max({ax, ad, 1.0});
    if (!std::isfinite(big * w * big))
      throw SampleError(n, ad > ax ? s_next_field : s_field,
                        "gives features too large for the estimate (largest |x| " + show(ax) + ", |x - gamma x'| " +
                            show(ad) + ", xi " + show(out.xi[n]) + "): their products overflow");
    if (!std::isfinite(out.xi[n] * out.r[n] * std::max(ax, 1.0)))
      throw SampleError(n, "reward",
                        "times its importance weight overflows (reward " + show(out.r[n]) + ", xi " +
                            show(out.xi[n]) + ", largest |x| " + show(ax) + ")");
  }
}

/// The columns the conversion reads are there, with the log's length.
void require_columns(const LoggedData& log, const LogConversion& c, std::size_t m, bool columns, bool target_policy) {
  const std::size_t N = log.size(), sd = static_cast<std::size_t>(log.state_dim),
                    ad = static_cast<std::size_t>(log.action_dim);
  if (columns) {
    need(log.x.size() == N * m, "x");
    need(log.x_next.size() == N * m, "x_next");
  } else {
    need(sd > 0 && log.states.size() == N * sd, "state");
    need(log.next_states.size() == N * sd, "next_state");
  }
  need(log.terminal.empty() || log.terminal.size() == N, "terminal");
  need(log.truncated.empty() || log.truncated.size() == N, "truncated");
  switch (c.weights) {
    case WeightSource::kProbabilities:
      need(log.behaviour_prob.size() == N, "behaviour_prob");
      if (target_policy) {
        need(sd > 0 && log.states.size() == N * sd, "state (the target policy reads it)");
        need(ad > 0 && log.actions.size() == N * ad, "action (the target policy reads it)");
      } else {
        need(log.target_prob.size() == N, "target_prob");
      }
      break;
    case WeightSource::kLogRatio: need(log.log_ratio.size() == N, "log_ratio"); break;
    case WeightSource::kXi: need(log.xi.size() == N, "xi"); break;
    case WeightSource::kOnPolicy: break;
  }
}

/// The episode flags, checked and counted.
LogSummary count_flags(const LoggedData& log) {
  LogSummary sum;
  sum.transitions = log.size();
  for (const auto* flags : {&log.terminal, &log.truncated}) {
    const char* field = flags == &log.terminal ? "terminal" : "truncated";
    for (std::size_t n = 0; n < flags->size(); ++n) {
      const std::uint8_t f = (*flags)[n];
      if (f > 1) throw SampleError(n, field, "must be 0 or 1 (got " + std::to_string(f) + ")");
      (flags == &log.terminal ? sum.terminal : sum.truncated) += f;
    }
  }
  return sum;
}

/// log xi per sample, from the probabilities (or the target policy), a log-ratio or a xi
/// column; empty on-policy. Every refusal names its sample.
std::vector<double> log_weights(const LoggedData& log, std::size_t N, const LogConversion& c, bool target_policy) {
  const std::size_t sd = static_cast<std::size_t>(log.state_dim),
                    ad = static_cast<std::size_t>(log.action_dim);
  std::vector<double> lx;
  if (c.weights != WeightSource::kOnPolicy) lx.resize(N);
  switch (c.weights) {
    case WeightSource::kProbabilities: {
      std::unique_ptr<TargetLogDensity> pi;
      if (target_policy) pi = std::make_unique<TargetLogDensity>(*c.target, log.state_dim, log.action_dim);
      for (std::size_t n = 0; n < N; ++n) {
        const double mu = log.behaviour_prob[n];
        double log_pi = 0.0;
        if (pi) {
          for (std::size_t i = 0; i < sd; ++i) finite(log.states[n * sd + i], n, "state");
          for (std::size_t i = 0; i < ad; ++i) finite(log.actions[n * ad + i], n, "action");
          bool ok = true;
          log_pi = (*pi)(&log.states[n * sd], &log.actions[n * ad], &ok);
          if (!ok)
            throw SampleError(n, "state", "is not a state and action of the tabular target policy (state " +
                                              show(log.states[n * sd]) + ", action " + show(log.actions[n * ad]) +
                                              "; both must be indices of target_policy.probabilities)");
        } else {
          const double p = log.target_prob[n];
          probability(p, n, "target_prob", c.discrete_actions, false);
          log_pi = p > 0.0 ? std::log(p) : -std::numeric_limits<double>::infinity();
        }
        if (mu == 0.0 && log_pi > -std::numeric_limits<double>::infinity())
          throw SampleError(n, "behaviour_prob",
                            "is 0 where the target's probability is " + show(std::exp(log_pi)) +
                                " > 0: the behaviour could not have taken this action, and the ratio pi/mu is infinite");
        probability(mu, n, "behaviour_prob", c.discrete_actions, true);
        lx[n] = log_pi - std::log(mu);
      }
      break;
    }
    case WeightSource::kLogRatio:
      for (std::size_t n = 0; n < N; ++n) {
        const double v = log.log_ratio[n];
        if (!(v == -std::numeric_limits<double>::infinity())) finite(v, n, "log_ratio");  // -inf: pi = 0, valid
        lx[n] = v;
      }
      break;
    case WeightSource::kXi:
      for (std::size_t n = 0; n < N; ++n) {
        const double v = log.xi[n];
        finite(v, n, "xi");
        if (!(v >= 0.0)) throw SampleError(n, "xi", "must be >= 0 (got " + show(v) + ")");
        lx[n] = v > 0.0 ? std::log(v) : -std::numeric_limits<double>::infinity();
      }
      break;
    case WeightSource::kOnPolicy: break;
  }
  return lx;
}

/// xi = exp(log xi) (a xi column as it is) into out.xi, and the diagnostics of the weights.
ImportanceDiagnostics importance_weights(const std::vector<double>& lx, const LoggedData& log, std::size_t N,
                                         const LogConversion& c, LocalDataset& out, LogSummary& sum) {
  ImportanceDiagnostics dg;
  if (lx.empty()) {
    out.xi.assign(N, 1.0);
    dg.effective_sample_size = static_cast<double>(N);
  } else {
    out.xi.resize(N);
    const char* field = c.weights == WeightSource::kLogRatio ? "log_ratio" : c.weights == WeightSource::kXi ? "xi" : "behaviour_prob";
    for (std::size_t n = 0; n < N; ++n) {
      // exp overflows above ~709: such a ratio carries no usable information.
      if (!(lx[n] < 700.0))
        throw SampleError(n, field, "gives an importance weight that overflows (log xi = " + show(lx[n]) +
                                        "): the behaviour policy is too far from the target here");
      // A xi column is taken as it is (its log only serves the diagnostics).
      out.xi[n] = c.weights == WeightSource::kXi ? log.xi[n] : std::exp(lx[n]);
      if (out.xi[n] == 0.0) ++sum.zero_weight;
    }
    dg.min_log_xi = *std::min_element(lx.begin(), lx.end());
    dg.max_log_xi = *std::max_element(lx.begin(), lx.end());
    // ESS = exp(2 LSE(l) - LSE(2 l)), stable for any range of log weights; 0 when every weight is.
    if (dg.max_log_xi > -std::numeric_limits<double>::infinity()) {
      double s1 = 0.0, s2 = 0.0;
      for (double l : lx) {
        s1 += std::exp(l - dg.max_log_xi);
        s2 += std::exp(2.0 * (l - dg.max_log_xi));
      }
      dg.effective_sample_size = s1 * s1 / s2;
    }
  }
  dg.collapsed = dg.effective_sample_size < c.ess_warn_fraction * static_cast<double>(N);
  return dg;
}

/// x and x' into out (x' = 0 where the transition is terminal): the log's own columns, or the
/// feature map of s and s'. The log's columns are released as they are consumed.
void features(LoggedData& log, std::size_t N, const FeatureSpec& fs, bool columns, LocalDataset& out) {
  const std::size_t m = static_cast<std::size_t>(out.M), sd = static_cast<std::size_t>(log.state_dim);
  auto terminal = [&](std::size_t n) { return !log.terminal.empty() && log.terminal[n] != 0; };
  if (columns) {
    for (std::size_t n = 0; n < N; ++n) {
      for (std::size_t i = 0; i < m; ++i) finite(log.x[n * m + i], n, "x");
      if (terminal(n))
        std::fill(log.x_next.begin() + static_cast<std::ptrdiff_t>(n * m), log.x_next.begin() + static_cast<std::ptrdiff_t>((n + 1) * m), 0.0);
      else
        for (std::size_t i = 0; i < m; ++i) finite(log.x_next[n * m + i], n, "x_next");
    }
    out.x = std::move(log.x);
    out.x_next = std::move(log.x_next);
  } else {
    out.x.resize(N * m);
    out.x_next.resize(N * m);
    auto map = [&](const double* s, std::size_t n, const char* field, double* x) {
      for (std::size_t i = 0; i < sd; ++i) finite(s[i], n, field);
      if (!compute_features(fs, s, x))
        throw SampleError(n, field,
                          "is not a state of the " + to_string(fs.kind) + " features (got " + show(s[0]) +
                              (fs.kind == FeatureKind::kOneHot ? "; one_hot needs an integer in 0.." + std::to_string(fs.states - 1) : std::string()) +
                              ")");
    };
    for (std::size_t n = 0; n < N; ++n) {
      map(&log.states[n * sd], n, "state", &out.x[n * m]);
      if (terminal(n))
        std::fill(out.x_next.begin() + static_cast<std::ptrdiff_t>(n * m), out.x_next.begin() + static_cast<std::ptrdiff_t>((n + 1) * m), 0.0);
      else
        map(&log.next_states[n * sd], n, "next_state", &out.x_next[n * m]);
    }
    release(log.states);
    release(log.next_states);
  }
}

}  // namespace

LocalDataset to_local_dataset(LoggedData&& log, const LogConversion& c, ImportanceDiagnostics* diag, LogSummary* summary) {
  const std::size_t N = log.size();
  if (N == 0) throw InvalidArgument("the log holds no transitions");
  FeatureSpec fs = c.features;
  const bool columns = fs.kind == FeatureKind::kColumns;
  if (columns)
    fs.columns = log.columns;
  else
    fs.state_dim = log.state_dim;
  const int M = feature_dim(fs, kMaxMdpFeatures);
  const bool target_policy = c.weights == WeightSource::kProbabilities && c.target != nullptr &&
                             c.target->kind != TargetPolicy::Kind::kNone;
  require_columns(log, c, static_cast<std::size_t>(M), columns, target_policy);
  LogSummary sum = count_flags(log);

  LocalDataset out;
  out.agent = log.agent;
  out.M = M;
  out.gamma = c.gamma;
  for (std::size_t n = 0; n < N; ++n) finite(log.rewards[n], n, "reward");
  out.r = std::move(log.rewards);

  // Importance weights, in log space; then the columns only they read are released. (The log's
  // rewards are out.r now: the helpers take N, not log.size().)
  std::vector<double> lx = log_weights(log, N, c, target_policy);
  const ImportanceDiagnostics dg = importance_weights(lx, log, N, c, out, sum);
  release(lx);
  release(log.behaviour_prob);
  release(log.target_prob);
  release(log.log_ratio);
  release(log.xi);
  release(log.actions);

  features(log, N, fs, columns, out);
  release(log.terminal);
  release(log.truncated);
  check_magnitudes(out, columns);
  out.finalize();
  if (diag) *diag = dg;
  if (summary) *summary = sum;
  return out;
}

}  // namespace fdpe::core
