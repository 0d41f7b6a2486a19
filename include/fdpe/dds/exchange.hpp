#pragma once
// core::NeighbourExchange over Fast DDS: each agent sends its vector phi_i to its graph
// neighbours and collects theirs, for one (run, epoch, iteration) at a time.
//
// Traffic follows the graph's edges only. Agent k writes topic "fdpe_combine" in partition
// "agent.<k>"; its reader subscribes to the partitions "agent.<n>" of its neighbours n. So on a
// symmetric graph k's writer matches exactly deg(k) readers and its reader deg(k) writers.
// Doubles travel as CDR doubles: what collect() returns is bit-identical to what the
// neighbour published.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/exchange.hpp"
#include "fdpe/dds/participant.hpp"

namespace fdpe::dds {

/// Sample counters of one exchange (cumulative).
struct ExchangeCounters {
  std::uint64_t published = 0;   ///< samples written by publish()
  std::uint64_t accepted = 0;    ///< valid neighbour samples buffered for their round
  std::uint64_t stale = 0;       ///< dropped: round older than the one being collected
  std::uint64_t duplicates = 0;  ///< dropped: a vector for that (round, sender) was already in
  std::uint64_t rejected = 0;    ///< dropped: wrong run_id, not a neighbour, wrong length, non-finite
};

/// One agent's endpoint of the neighbour exchange.
///
/// Thread safety: one agent thread drives publish/collect/wait_*; stop() and the getters
/// (writer_matched, reader_matched, counters) may be called from any thread. Fast DDS listener
/// callbacks only copy samples and statuses into a queue; every check runs in collect().
class DdsNeighbourExchange final : public core::NeighbourExchange {
 public:
  /// Creates the publisher (partition "agent.<agent>"), the writer, and, when `neighbours` is
  /// not empty, the subscriber (partitions "agent.<n>") and the reader.
  /// Requires: neighbours ascending, unique, not containing `agent`; 1 <= dim <= 1024;
  /// run_id at most 64 characters. Throws core::InvalidArgument for those, std::runtime_error
  /// when Fast DDS refuses an entity (e.g. inconsistent QoS in the profile).
  DdsNeighbourExchange(Participant& participant, const config::DdsConfig& cfg, std::string run_id, int agent,
                       std::vector<int> neighbours, int dim);
  ~DdsNeighbourExchange() override;
  DdsNeighbourExchange(const DdsNeighbourExchange&) = delete;
  DdsNeighbourExchange& operator=(const DdsNeighbourExchange&) = delete;

  const std::vector<int>& neighbours() const override;

  /// Writes one CombineVector for `tag`. phi.size() must equal dim (throws core::InvalidArgument);
  /// throws std::runtime_error when the write fails.
  void publish(const core::IterationTag& tag, const std::vector<double>& phi) override;

  /// Waits up to DdsConfig::iteration_timeout_s for every neighbour's vector for exactly `tag`
  /// and points out[i] at neighbours()[i]'s (valid until the next collect()). While the swarm
  /// may still be starting, i.e. until start_timeout_s after this exchange was created, the
  /// wait may last until that start deadline instead: a neighbour's first rounds wait for its
  /// own start barrier, and that of its neighbours, hop by hop. Every
  /// log_interval_s it logs {"event":"waiting","for":"neighbour_vectors","tag":...,"missing":[ids]}.
  /// Samples are checked here: wrong run_id, a sender not among the neighbours, a length other
  /// than dim, or a non-finite value -> "sample_rejected" log and the rejected counter; a round
  /// older than `tag` -> stale; a second vector for the same (round, sender) -> duplicate. Vectors
  /// of later rounds are kept for their round.
  /// Returns kOk; kStopped after stop(); kPeerLost when a neighbour whose vector is missing has
  /// lost liveliness or unmatched (logged as "peer_lost" with its id); kTimeout otherwise.
  core::ExchangeStatus collect(const core::IterationTag& tag, std::vector<const double*>& out) override;

  /// Start barrier: waits until the writer matches >= deg readers and the reader >= deg writers
  /// (== on a closed swarm; a monitor tapping the partitions adds to the writer's count). Logs
  /// {"event":"waiting","for":"neighbour_matching","writer_matched":x,"reader_matched":y,
  /// "degree":d} every log_interval_s. Returns false on timeout or stop().
  bool wait_matched(double timeout_s);

  /// End barrier: waits until every matched neighbour reader acknowledged every sample written
  /// (DataWriter::wait_for_acknowledgments), logging {"for":"acknowledgments"} while waiting.
  /// Returns false on timeout or stop().
  bool wait_acknowledged(double timeout_s);

  /// Wakes every wait; later waits return at once (collect -> kStopped). Thread-safe and
  /// idempotent, but not async-signal-safe (it locks a mutex): call it from a thread, e.g. one
  /// that waits in sigwait(), not from a signal handler.
  void stop();

  int agent() const;
  int dim() const;
  int degree() const;
  /// Current PublicationMatchedStatus / SubscriptionMatchedStatus counts.
  int writer_matched() const;
  int reader_matched() const;
  ExchangeCounters counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
