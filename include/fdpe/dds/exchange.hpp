#pragma once
// core::NeighbourExchange over Fast DDS: net::PeerProtocol (handshake, vectors, re-requests,
// rejoin, replay checks, finish) carried on one topic along the graph's edges.
//
// Traffic follows the graph's edges only. Agent k writes topic "fdpe_combine" in partition
// "agent.<k>"; its reader subscribes to the partitions "agent.<n>" of its neighbours n. Doubles
// travel as CDR doubles: what collect() returns is bit-identical to what the neighbour
// published. Neighbours are identified by agent id and incarnation through the protocol's
// handshake, never by DDS GUID or matched counts: a SIGKILLed agent's endpoints stay matched
// (a ghost) until the participant lease ends, and a monitor or any foreign reader may match too.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/exchange.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/net/protocol.hpp"

namespace fdpe::dds {

/// Who the agent is and what its session looks like (the protocol's side of the exchange).
struct ExchangeSession {
  int agent = -1;
  std::vector<int> neighbours;        ///< ascending, unique, without `agent`
  int dim = 0;                        ///< 1..1024
  std::string run_id;                 ///< at most 64 characters
  std::uint64_t incarnation = 0;      ///< net::make_incarnation
  std::uint64_t fingerprint = 0;      ///< of the configuration that determines the bits
  core::RoundSchedule schedule;
  std::int64_t retention = 92;        ///< rounds kept for replays (3 x checkpoint interval + 2)
  std::uint32_t protocol = net::kProtocolVersion;  ///< the combine protocol spoken (another only in tests)
};

/// The protocol's timeouts as the configuration sets them.
net::ProtocolOptions protocol_options(const config::DdsConfig& cfg, std::int64_t retention);

/// One agent's endpoint of the neighbour exchange.
///
/// Thread safety: one agent thread calls every member except writer_matched() and
/// reader_matched(), which any thread may call. The stop token may be triggered from any thread:
/// it wakes the waits at once. Fast DDS listener callbacks only copy samples and statuses into
/// a queue; every check runs on the agent thread.
class DdsNeighbourExchange final : public core::NeighbourExchange {
 public:
  /// Creates the publisher (partition "agent.<agent>"), the writer, and, when there are
  /// neighbours, the subscriber (partitions "agent.<n>") and the reader. Throws
  /// core::InvalidArgument for a bad session, std::runtime_error when Fast DDS refuses an entity
  /// (e.g. inconsistent QoS in the profile).
  DdsNeighbourExchange(Participant& participant, const config::DdsConfig& cfg, ExchangeSession session,
                       core::StopToken stop = {});
  ~DdsNeighbourExchange() override;
  DdsNeighbourExchange(const DdsNeighbourExchange&) = delete;
  DdsNeighbourExchange& operator=(const DdsNeighbourExchange&) = delete;

  const std::vector<int>& neighbours() const override;

  /// Blocking versions of net::PeerProtocol's start, collect and finish (which document the
  /// statuses). They wait on a semaphore (detail::Doorbell) that new samples, liveliness events
  /// and the stop token ring, or until the protocol's next deadline; they never return kPending.
  /// While waiting they log {"event":"waiting","for":...} every dds.log_interval_s.
  core::ExchangeStatus start(const core::IterationTag& resume) override;
  /// Writes the vector for `tag`. phi.size() must equal dim (throws core::InvalidArgument);
  /// throws std::runtime_error when the DDS write fails.
  void publish(const core::IterationTag& tag, const std::vector<double>& phi) override;
  core::ExchangeStatus collect(const core::IterationTag& tag, const std::vector<const double*>*& out) override;
  core::ExchangeStatus finish() override;
  void abandon() override;
  void end_run_at(std::uint32_t run, std::int64_t epochs) override;

  /// The exchange part of a checkpoint. save(): between rounds; restore(): before start().
  net::PeerProtocol::State save() const;
  /// save() into a state saved before, reusing its vectors (net::PeerProtocol::save(State&)).
  void save(net::PeerProtocol::State& into) const;
  void restore(net::PeerProtocol::State s);

  const net::PeerProtocol& protocol() const;
  int agent() const;
  int dim() const;
  int degree() const;
  /// Current PublicationMatchedStatus / SubscriptionMatchedStatus counts (informational: ghosts
  /// and foreign readers count too). Any thread.
  int writer_matched() const;
  int reader_matched() const;
  /// Samples dropped before the protocol saw them (their writer's partition names another agent).
  std::uint64_t transport_rejected() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::dds
