#pragma once
// fdpe-sim's engine: K per-agent algorithm objects in one process, a perfect synchronous
// exchange, and observers for metrics. The DDS agent drives the same objects one per process.
#include <Eigen/Dense>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/core/exchange.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/core/stop.hpp"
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
  core::StepSchedule steps;                 ///< the steps it ran with (auto steps resolved)
  bool auto_steps = false;                  ///< they came from mu_theta: auto / mu_omega: auto
};

/// Agent `agent` alone: the same run on its own data only, a network of one (L = [1]), with the
/// network's q and its steps times alone_step_scale(); if that diverges, again with half the
/// factor, up to kAloneHalvings times (an ill-posed problem is only marginally stable, and the
/// comparison is about the problem, not the step). *step_scale, if given, receives the factor of
/// the returned run. Its curve measures the distance to the network's theta_o and theta_emp, so
/// it shows what cooperation adds. Its minibatch orders come from stream (seed, 0, kPermutation),
/// as every single-agent run's. The growth rule applies as to any run.
inline constexpr int kAloneHalvings = 6;
RunResult run_alone(const Scenario& sc, const config::Config& cfg, const config::RunConfig& run, int agent,
                    const core::StopToken& stop = {}, double* step_scale = nullptr);
/// The factor run_alone applies to the steps: min(1, ||C|| / ||C_k||, ||A|| / ||A_k||) with the
/// network's C and A per unit of tau (spectral norms). An agent's own curvature is larger than
/// the network's average where its data is concentrated on few features, and the network's steps
/// would make it diverge: the comparison is then about the problem, not about the step.
double alone_step_scale(const Scenario& sc, int agent, core::Regulariser U);

/// The growth rule of algorithm.divergence_growth: a run not already diverged whose mean squared
/// empirical error at some epoch end exceeds `growth` times its value at epoch 0 (when that is
/// > 0) is marked diverged at the first such epoch, with a one-line reason in `error`. Its curve
/// and final thetas stay as recorded. Returns whether it marked the run. The simulator and
/// fdpe-swarm apply it to the same curve, so they agree.
bool detect_error_growth(RunResult& r, double growth);

/// Watches the loop; does the I/O so the loop itself does none.
class Observer {
 public:
  virtual ~Observer() = default;
  virtual void on_run_start(const config::RunConfig& /*run*/, std::int64_t /*epochs*/) {}
  virtual void on_epoch(const config::RunConfig& /*run*/, const EpochMetrics& /*m*/) {}
  virtual void on_run_end(const RunResult& /*r*/) {}
};

/// The perfect network of the simulator: K agents driven in lockstep in one process, each
/// through its own core::NeighbourExchange endpoint. Zero-copy: collect(k) hands agent k
/// pointers to its neighbours' published vectors themselves. That is valid for lockstep
/// driving: all publishes of a round happen before any collect of that round, and a published
/// vector stays untouched until every neighbour has combined it (local_step's result lives
/// until the next local_step, which comes after the round's combines). Tags are not checked:
/// the lockstep driver cannot mix rounds.
///
/// local_step returns the same buffer every round, so each agent's pointer list is built once,
/// when its neighbours first publish, and a round costs one pointer compare per agent: no
/// per-round lookup or copy.
class LockstepNetwork {
 public:
  explicit LockstepNetwork(const Network& net);
  LockstepNetwork(const LockstepNetwork&) = delete;
  LockstepNetwork& operator=(const LockstepNetwork&) = delete;
  /// Agent k's endpoint; valid as long as the network.
  core::NeighbourExchange& endpoint(int k) { return endpoints_[static_cast<std::size_t>(k)]; }

 private:
  class Endpoint final : public core::NeighbourExchange {
   public:
    Endpoint(LockstepNetwork& net, int k)
        : net_(&net), k_(static_cast<std::size_t>(k)), slot_(&net.slots_[k_]), list_(&net.lists_[k_]) {}
    const std::vector<int>& neighbours() const override { return net_->neighbours_[k_]; }
    void publish(const core::IterationTag&, const std::vector<double>& phi) override {
      if (phi.data() != *slot_) net_->repoint(k_, phi.data());
    }
    core::ExchangeStatus collect(const core::IterationTag&, const std::vector<const double*>*& out) override {
      out = list_;
      return core::ExchangeStatus::kOk;
    }
    Lockstep lockstep() const override { return {slot_, list_}; }

   private:
    LockstepNetwork* net_;
    std::size_t k_;
    const double* const* slot_;                 ///< &net.slots_[k]: the vectors never move
    const std::vector<const double*>* list_;    ///< &net.lists_[k]
  };
  void repoint(std::size_t k, const double* phi);
  std::vector<std::vector<int>> neighbours_;
  std::vector<const double*> slots_;                ///< agent k's published vector
  std::vector<std::vector<const double*>> lists_;   ///< agent k's neighbours' vectors
  /// readers_[k]: the (agent, index) pairs where agent k's vector sits in lists_.
  std::vector<std::vector<std::pair<std::size_t, std::size_t>>> readers_;
  std::vector<Endpoint> endpoints_;
};

/// Agent `agent`'s algorithm factory for AgentRunner: run i of the session is runs[i]. Shared
/// by the simulator and fdpe-agent, so that both build exactly the same objects. `net` must
/// outlive the factory.
core::AgentRunner::Factory algorithm_factory(const config::Config& cfg, std::vector<config::RunConfig> runs,
                                             int agent, std::shared_ptr<const core::LocalDataset> data,
                                             core::ProblemSpec spec, const Network& net);

/// Runs one algorithm for cfg.algorithm.epochs epochs over all K agents: K core::AgentRunners
/// stepped round by round (all sends, then all receives) against a LockstepNetwork. Divergence
/// ends the run early with diverged=true (the curve holds what happened before). `stop` aborts
/// between epochs. run_index numbers the run within a session (IterationTag::run on the DDS
/// swarm); the lockstep network needs no tags, so results do not depend on it.
RunResult run_simulation(const Scenario& sc, const config::Config& cfg, const config::RunConfig& run,
                         std::uint32_t run_index, Observer* observer = nullptr, const core::StopToken& stop = {});

}  // namespace fdpe::sim
