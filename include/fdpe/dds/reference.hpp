#pragma once
// Reference I/O: the data generator publishes the closed-form references of a run (theta_o,
// theta_emp, omega_emp), keyed by run_id, RELIABLE + TRANSIENT_LOCAL, so agents and monitors
// can report their errors. Topic "fdpe_reference".
#include <atomic>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"

namespace fdpe::dds {

/// Wire bounds: run_id <= 64 characters, each vector <= 1024 values.
struct Reference {
  std::string run_id;
  std::vector<double> theta_o;    ///< the true value-function parameters
  std::vector<double> theta_emp;  ///< network empirical saddle point, theta part
  std::vector<double> omega_emp;  ///< network empirical saddle point, omega part
};

/// One thread uses it.
class ReferencePublisher {
 public:
  ReferencePublisher(Participant& participant, const config::DdsConfig& cfg);
  ~ReferencePublisher();
  ReferencePublisher(const ReferencePublisher&) = delete;
  ReferencePublisher& operator=(const ReferencePublisher&) = delete;

  /// Writes `r` (replacing an earlier one of the same run_id). Throws core::InvalidArgument
  /// when a field exceeds its wire bound, std::runtime_error when the write fails.
  void publish(const Reference& r);
  int matched_readers() const;
  bool wait_acknowledged(double timeout_s, const core::StopToken& stop = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One thread uses it.
class ReferenceSubscriber {
 public:
  /// Only references of `run_id` are kept.
  ReferenceSubscriber(Participant& participant, const config::DdsConfig& cfg, std::string run_id);
  ~ReferenceSubscriber();
  ReferenceSubscriber(const ReferenceSubscriber&) = delete;
  ReferenceSubscriber& operator=(const ReferenceSubscriber&) = delete;

  /// The latest reference received so far, without waiting.
  std::optional<Reference> latest();
  /// Waits up to timeout_s for a reference (logs {"for":"reference"} every log_interval_s).
  /// nullopt on timeout or when *stop becomes true.
  std::optional<Reference> wait_for(double timeout_s, const core::StopToken& stop = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
