#include "fdpe/problem/results.hpp"

#include <iomanip>
#include <limits>
#include <sstream>

namespace fdpe::problem {

EpochMetrics epoch_metrics(std::int64_t epoch, const std::vector<Eigen::VectorXd>& thetas,
                           const Eigen::VectorXd& theta_o, const Eigen::VectorXd& theta_emp) {
  EpochMetrics m;
  m.epoch = epoch;
  if (thetas.empty()) return m;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(thetas.front().size());
  for (const auto& t : thetas) mean += t;
  mean /= static_cast<double>(thetas.size());
  // No theta_o (logged data): sq_error is NaN, "unknown", never a distance to a made-up vector.
  const bool have_o = theta_o.size() > 0, have_emp = theta_emp.size() > 0;
  if (!have_o) m.sq_error = std::numeric_limits<double>::quiet_NaN();
  if (!have_emp) m.sq_emp_error = std::numeric_limits<double>::quiet_NaN();
  for (const auto& t : thetas) {
    if (have_o) m.sq_error += (t - theta_o).squaredNorm();
    if (have_emp) m.sq_emp_error += (t - theta_emp).squaredNorm();
    m.disagreement += (t - mean).squaredNorm();
  }
  const double K = static_cast<double>(thetas.size());
  m.sq_error /= K;
  m.sq_emp_error /= K;
  m.disagreement /= K;
  return m;
}

bool detect_error_growth(RunResult& r, double growth) {
  if (r.diverged || r.curve.empty() || !(r.curve.front().sq_emp_error > 0.0)) return false;
  const double first = r.curve.front().sq_emp_error;
  for (const EpochMetrics& m : r.curve) {
    if (!(m.sq_emp_error > growth * first)) continue;
    std::ostringstream why;
    why << std::setprecision(3) << core::to_string(r.kind) << " diverged: its mean squared empirical error grew from " << first
        << " at epoch 0 to " << m.sq_emp_error << " at epoch " << m.epoch << ", more than algorithm.divergence_growth = "
        << growth << " times";
    r.diverged = true;
    r.diverged_epoch = m.epoch;
    r.error = why.str();
    return true;
  }
  return false;
}

}  // namespace fdpe::problem
