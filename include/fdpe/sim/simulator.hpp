#pragma once
// fdpe-sim's engine: K per-agent algorithm objects in one process, a perfect synchronous
// exchange, and observers for metrics. The DDS agent drives the same objects one per process.
#include <Eigen/Dense>
#include <atomic>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/sim/scenario.hpp"

namespace fdpe::sim {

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
};

/// Watches the loop; does the I/O so the loop itself does none.
class Observer {
 public:
  virtual ~Observer() = default;
  virtual void on_run_start(const config::RunConfig& /*run*/, std::int64_t /*epochs*/) {}
  virtual void on_epoch(const config::RunConfig& /*run*/, const EpochMetrics& /*m*/) {}
  virtual void on_run_end(const RunResult& /*r*/) {}
};

/// In-memory exchange for K agents driven in lockstep in one process. Zero-copy: collect(k)
/// hands agent k pointers to its neighbours' published vectors themselves. That is valid for
/// lockstep driving: all publishes of a round happen before any collect of that round, and a
/// published vector stays untouched until every neighbour has combined it (local_step's result
/// lives until the next local_step, which comes after the round's combines).
///
/// local_step returns the same buffer every round, so each agent's pointer list is built once,
/// when its neighbours first publish, and a round costs one pointer compare per agent: no
/// per-round lookup, copy or virtual call. A vector published at a new address is re-pointed.
class InMemoryExchange {
 public:
  explicit InMemoryExchange(const Network& net);
  /// Agent k's vector of this round.
  void publish(int k, const std::vector<double>& phi) {
    if (phi.data() != slots_[static_cast<std::size_t>(k)]) repoint(k, phi.data());
  }
  /// The vectors of agent k's neighbours (ascending id) for this round.
  const std::vector<const double*>& collect(int k) const { return lists_[static_cast<std::size_t>(k)]; }

 private:
  void repoint(int k, const double* phi);
  std::vector<const double*> slots_;                ///< agent k's published vector
  std::vector<std::vector<const double*>> lists_;   ///< agent k's neighbours' vectors
  /// readers_[k]: the (agent, index) pairs where agent k's vector sits in lists_.
  std::vector<std::vector<std::pair<std::size_t, std::size_t>>> readers_;
};

/// Runs one algorithm for cfg.algorithm.epochs epochs over all K agents. Divergence ends the
/// run early with diverged=true (the curve holds what happened before). `stop` (optional)
/// aborts between epochs. run_index numbers the run within a session (IterationTag::run on the
/// DDS swarm); the lockstep in-memory exchange needs no tags, so results do not depend on it.
RunResult run_simulation(const Scenario& sc, const config::Config& cfg, const config::RunConfig& run,
                         std::uint32_t run_index, Observer* observer = nullptr,
                         const std::atomic<bool>* stop = nullptr);

}  // namespace fdpe::sim
