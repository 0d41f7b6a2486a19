#pragma once
// What a run of an algorithm over the network gives: its learning curve and each agent's final
// theta. fdpe-sim computes it in one process; fdpe-swarm gathers it from the agents' results
// files; the report writes it. A results model, not a simulator type.
#include <Eigen/Dense>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "fdpe/core/algorithm.hpp"

namespace fdpe::problem {

/// Network-average metrics at an epoch boundary (epoch 0 = initial point).
struct EpochMetrics {
  std::int64_t epoch = 0;
  double sq_error = 0.0;      ///< mean_k ||theta_k - theta_o||^2
  double sq_emp_error = 0.0;  ///< mean_k ||theta_k - theta_emp||^2
  double disagreement = 0.0;  ///< mean_k ||theta_k - mean_j theta_j||^2
};

/// Metrics of the agents' thetas against the references.
EpochMetrics epoch_metrics(std::int64_t epoch, const std::vector<Eigen::VectorXd>& thetas,
                           const Eigen::VectorXd& theta_o, const Eigen::VectorXd& theta_emp);

/// The outcome of one algorithm run over the whole network.
struct RunResult {
  std::string name;
  core::AlgorithmKind kind = core::AlgorithmKind::kFastDiffusion;
  std::vector<EpochMetrics> curve;          ///< epochs 0..E (or until divergence)
  std::vector<Eigen::VectorXd> final_theta; ///< per agent
  bool diverged = false;
  std::int64_t diverged_epoch = -1;
  std::string error;                        ///< divergence message
  double seconds = 0.0;                     ///< wall time of the run
  core::StepSchedule steps;                 ///< the steps it ran with (auto steps resolved)
  bool auto_steps = false;                  ///< they came from mu_theta: auto / mu_omega: auto
  /// The stopping rule (algorithm.tolerance): the run ended after this many epochs, before
  /// algorithm.epochs (-1: it ran to the cap, or no tolerance).
  std::int64_t stopped_epoch = -1;
  /// The last vote's network maxima of the relative change and disagreement (NaN: no vote yet).
  bool votes_decided = false;
  double last_change = std::numeric_limits<double>::quiet_NaN();
  double last_agree = std::numeric_limits<double>::quiet_NaN();
};

/// The growth rule of algorithm.divergence_growth: a run not already diverged whose mean squared
/// empirical error at some epoch end exceeds `growth` times its value at epoch 0 (when that is
/// > 0) is marked diverged at the first such epoch, with a one-line reason in `error`. Its curve
/// and final thetas stay as recorded. Returns whether it marked the run. The simulator and
/// fdpe-swarm apply it to the same curve, so they agree.
bool detect_error_growth(RunResult& r, double growth);

}  // namespace fdpe::problem
