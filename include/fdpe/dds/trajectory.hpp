#pragma once
// Trajectory I/O: the data generator publishes each agent's raw experience once, keyed by agent
// id, RELIABLE + TRANSIENT_LOCAL, so agents that start late still receive theirs.
// Topic "fdpe_trajectory"; wire bounds: behaviour <= 4096 values, each of states, actions,
// rewards and next_states <= 200000 values.
#include <atomic>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/core/problem.hpp"
#include "fdpe/dds/participant.hpp"

namespace fdpe::dds {

/// Data generator side. One thread uses it (publish and waits are not concurrent).
class TrajectoryPublisher {
 public:
  /// Throws std::runtime_error when Fast DDS refuses the writer.
  TrajectoryPublisher(Participant& participant, const config::DdsConfig& cfg);
  ~TrajectoryPublisher();
  TrajectoryPublisher(const TrajectoryPublisher&) = delete;
  TrajectoryPublisher& operator=(const TrajectoryPublisher&) = delete;

  /// Writes `data` as the trajectory of agent data.agent for run `run_id` (replacing any earlier
  /// one of that agent). Throws core::InvalidArgument when data.validate() fails, a field
  /// exceeds its wire bound or run_id is longer than 64; std::runtime_error when the write fails.
  void publish(const core::RawDataset& data, const std::string& run_id);

  /// Number of matched trajectory readers.
  int matched_readers() const;
  /// Waits until at least `count` readers are matched. Logs {"for":"trajectory_readers"} every
  /// log_interval_s. False on timeout or *stop.
  bool wait_for_readers(int count, double timeout_s, const core::StopToken& stop = {});
  /// Waits until every matched reader acknowledged every trajectory. False on timeout or *stop.
  bool wait_acknowledged(double timeout_s, const core::StopToken& stop = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Agent side (or a monitor with only_agent = -1). One thread uses it.
class TrajectorySubscriber {
 public:
  /// Subscribes to trajectories of run `run_id`. With only_agent >= 0 the reader uses a
  /// content-filtered topic ("agent = only_agent"), so other agents' trajectories do not reach
  /// this process. Throws std::runtime_error when Fast DDS refuses an entity.
  TrajectorySubscriber(Participant& participant, const config::DdsConfig& cfg, std::string run_id,
                       int only_agent = -1);
  ~TrajectorySubscriber();
  TrajectorySubscriber(const TrajectorySubscriber&) = delete;
  TrajectorySubscriber& operator=(const TrajectorySubscriber&) = delete;

  /// Waits up to timeout_s for a valid trajectory of `agent` and run_id and returns it. Samples
  /// of another run_id, with inconsistent sizes or non-finite values (RawDataset::validate()),
  /// are rejected with a "sample_rejected" log line; a later valid sample still counts. Logs
  /// {"event":"waiting","for":"trajectory","agent":...} every log_interval_s. Returns nullopt on
  /// timeout or when *stop becomes true. Requires agent == only_agent when only_agent >= 0. The
  /// dataset is handed over: received() no longer holds it (an agent keeps one copy, not two).
  std::optional<core::RawDataset> wait_for(int agent, double timeout_s, const core::StopToken& stop = {});

  /// The valid trajectories received so far and not handed over by wait_for, by agent (non-blocking).
  std::map<int, core::RawDataset> received();
  /// Number of samples rejected so far.
  std::uint64_t rejected() const;
  int matched_writers() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
