#pragma once
// Status I/O: every agent publishes its progress and result, keyed by agent id, RELIABLE +
// TRANSIENT_LOCAL (latest per agent), so the data generator and monitors joining late see the
// current state of each agent. Topic "fdpe_status".
//
// Agent k's writer lives in partition "agent.<k>" and readers subscribe to "agent.*": a status
// claiming agent j from a writer outside "agent.<j>" is rejected (sample_rejected, reason
// sender_mismatch). With DDS-Security the permissions grant partition agent.<k> to agent k's
// certificate only, so each status is bound to the identity that sent it (docs/security.md).
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"

namespace fdpe::dds {

/// One agent's status, as it travels (wire bounds: run_id <= 64 and state <= 32 characters,
/// theta <= 1024 values).
struct AgentStatus {
  int agent = 0;
  std::string run_id;
  std::uint64_t incarnation = 0;  ///< the sending process's incarnation (new at every start)
  std::uint32_t run = 0;
  std::int64_t epoch = 0;
  std::int32_t iteration = 0;
  std::string state;            ///< "waiting", "data_received", "running", "done", "failed", ...
  std::vector<double> theta;    ///< current estimate (may be empty)
  double sq_error = 0.0;        ///< ||theta - theta_o||^2 (NaN when unknown)
  double sq_emp_error = 0.0;    ///< ||theta - theta_emp||^2 (NaN when unknown)
  std::int64_t timestamp_ns = 0;  ///< sender's system clock; publish() fills it when 0
};

/// Agent side. One thread uses it.
class StatusPublisher {
 public:
  /// The status writer of agent `agent` (partition "agent.<agent>"). Throws std::runtime_error
  /// when Fast DDS refuses the writer (also a permission denied under DDS-Security).
  StatusPublisher(Participant& participant, const config::DdsConfig& cfg, int agent);
  ~StatusPublisher();
  StatusPublisher(const StatusPublisher&) = delete;
  StatusPublisher& operator=(const StatusPublisher&) = delete;

  /// Writes `s` (replacing the previous status of s.agent). Throws core::InvalidArgument when
  /// a field exceeds its wire bound or s.agent is not this writer's agent, std::runtime_error
  /// when the write fails.
  void publish(const AgentStatus& s);
  int matched_readers() const;
  /// Waits until every matched reader acknowledged the last status. False on timeout or *stop.
  bool wait_acknowledged(double timeout_s, const core::StopToken& stop = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Data generator / monitor side: the latest status of each agent. One thread uses it.
class StatusSubscriber {
 public:
  /// run_id empty = every run; otherwise statuses of other runs are ignored (logged at debug).
  /// Throws std::runtime_error when Fast DDS refuses the reader.
  StatusSubscriber(Participant& participant, const config::DdsConfig& cfg, std::string run_id = "");
  ~StatusSubscriber();
  StatusSubscriber(const StatusSubscriber&) = delete;
  StatusSubscriber& operator=(const StatusSubscriber&) = delete;

  using StatusMap = std::map<int, AgentStatus>;
  /// The latest status per agent received so far (non-blocking).
  const StatusMap& latest();
  /// Waits until pred(latest statuses) is true; pred runs on the calling thread each time new
  /// statuses arrive. Logs {"event":"waiting","for":what,"agents_reporting":n} every
  /// log_interval_s. Returns false on timeout or when *stop becomes true.
  bool wait_until(const std::function<bool(const StatusMap&)>& pred, double timeout_s,
                  const core::StopToken& stop = {}, const std::string& what = "agent_status");
  int matched_writers() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
