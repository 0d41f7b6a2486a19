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
#include "fdpe/problem/results.hpp"
#include "fdpe/problem/scenario.hpp"

namespace fdpe::sim {



/// Agent `agent` alone: the same run on its own data only, a network of one (L = [1]), with the
/// network's q and its steps times problem::alone_step_scale(); if that diverges, again with half the
/// factor, up to kAloneHalvings times (an ill-posed problem is only marginally stable, and the
/// comparison is about the problem, not the step). *step_scale, if given, receives the factor of
/// the returned run. Its curve measures the distance to the network's theta_o and theta_emp, so
/// it shows what cooperation adds. Its minibatch orders come from stream (seed, 0, kPermutation),
/// as every single-agent run's. The growth rule applies as to any run.
inline constexpr int kAloneHalvings = 6;
problem::RunResult run_alone(const problem::Scenario& sc, const config::Config& cfg, const config::RunConfig& run, int agent,
                    const core::StopToken& stop = {}, double* step_scale = nullptr);


/// Watches the loop; does the I/O so the loop itself does none.
class Observer {
 public:
  virtual ~Observer() = default;
  virtual void on_run_start(const config::RunConfig& /*run*/, std::int64_t /*epochs*/) {}
  virtual void on_epoch(const config::RunConfig& /*run*/, const problem::EpochMetrics& /*m*/) {}
  virtual void on_run_end(const problem::RunResult& /*r*/) {}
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
  explicit LockstepNetwork(const problem::Network& net);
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


/// Runs one algorithm for cfg.algorithm.epochs epochs over all K agents: K core::AgentRunners
/// stepped round by round (all sends, then all receives) against a LockstepNetwork. Divergence
/// ends the run early with diverged=true (the curve holds what happened before). `stop` aborts
/// between epochs. run_index numbers the run within a session (IterationTag::run on the DDS
/// swarm); the lockstep network needs no tags, so results do not depend on it.
problem::RunResult run_simulation(const problem::Scenario& sc, const config::Config& cfg, const config::RunConfig& run,
                         std::uint32_t run_index, Observer* observer = nullptr, const core::StopToken& stop = {});

}  // namespace fdpe::sim
