#pragma once
// One agent's logged transitions as a reader found them (problem/dataset.hpp reads CSV and
// HDF5), and their conversion into a LocalDataset: features of s and s', importance weights, and
// episode ends. Pure computation: no I/O.
//
// Episode ends: a terminal transition does not bootstrap, its x' counts as 0 (so d = x and
// A_n = xi x x^T); a truncated one ends its episode for a reason outside the problem (a time
// limit) and bootstraps from s' like any other.
#include <cstdint>
#include <string>
#include <vector>

#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/features.hpp"
#include "fdpe/core/importance.hpp"
#include "fdpe/core/problem.hpp"

namespace fdpe::core {

/// The columns of one agent's log, row-major, N rows. Empty vectors are columns the log does not
/// have (the conversion says which it needs).
struct LoggedData {
  int agent = 0;
  int state_dim = 0, action_dim = 0;
  std::vector<double> states, actions, rewards, next_states;  ///< N x state_dim, N x action_dim, N, N x state_dim
  std::vector<std::uint8_t> terminal, truncated;              ///< N each (0 or 1), or empty
  std::vector<double> behaviour_prob, target_prob, log_ratio, xi;  ///< N each, or empty
  int columns = 0;                                            ///< features: columns (M)
  std::vector<double> x, x_next;                              ///< N x columns
  std::size_t size() const { return rewards.size(); }
};

/// A value of one transition that cannot be used. `sample` is its index in the LoggedData and
/// `field` the column's role (state, action, reward, next_state, terminal, behaviour_prob,
/// target_prob, log_ratio, xi, x, x_next); what() says what is wrong with it, without the place,
/// which the reader adds (file, row or episode, column name).
class SampleError : public InvalidArgument {
 public:
  SampleError(std::size_t sample, std::string field, const std::string& problem)
      : InvalidArgument(problem), sample_(sample), field_(std::move(field)) {}
  std::size_t sample() const noexcept { return sample_; }
  const std::string& field() const noexcept { return field_; }

 private:
  std::size_t sample_;
  std::string field_;
};

/// How a log becomes a LocalDataset.
struct LogConversion {
  FeatureSpec features;  ///< state_dim is the log's
  double gamma = 0.0;
  WeightSource weights = WeightSource::kProbabilities;
  bool discrete_actions = true;       ///< probabilities above 1 are refused
  const TargetPolicy* target = nullptr;  ///< with kProbabilities, instead of target_prob (kind != kNone)
  double ess_warn_fraction = 0.1;
};

/// Counts of a converted log, for its summary.
struct LogSummary {
  std::size_t transitions = 0;
  std::size_t terminal = 0, truncated = 0;
  std::size_t zero_weight = 0;  ///< transitions with pi(a|s) = 0 (xi = 0)
};

/// The LocalDataset of a log: x = f(s), x' = f(s') (0 where terminal), r, and xi = exp(log pi -
/// log mu). Consumes `log` (its columns are released as they are converted, so the peak memory is
/// the log plus the result). Refuses, with a SampleError naming the sample and the field:
///  - a non-finite value in any column it reads;
///  - mu <= 0 (mu = 0 with pi > 0: the target takes an action the behaviour never could);
///  - a probability above 1 with discrete actions; pi < 0;
///  - xi < 0; a log ratio or a xi that overflows (log xi >= 700);
///  - a state the features do not map (one_hot: not an integer in 0..states-1; a tabular target:
///    not an index of its table);
///  - a terminal or truncated flag other than 0 and 1.
/// Throws InvalidArgument for a log that lacks a column the conversion needs. pi = 0 is valid
/// (xi = 0). diag receives the weights' diagnostics (ESS in log space), summary the counts.
LocalDataset to_local_dataset(LoggedData&& log, const LogConversion& conv, ImportanceDiagnostics* diag = nullptr,
                              LogSummary* summary = nullptr);

}  // namespace fdpe::core
