#pragma once
// An in-memory network of PeerProtocol endpoints with injected faults and an injected clock
// (leveldb's fault-injecting Env, for the exchange). Every agent's endpoint is a
// core::NeighbourExchange that never blocks: it returns kPending, and the test steps the
// AgentRunners of all agents on one thread, advancing the ManualClock to the next deadline
// whenever nobody can move. So drops, duplicates, reorders, delays, peer loss, freezes,
// restarts from checkpoints, timeouts and divergence all run deterministically, in one process,
// with the same protocol code as the DDS swarm.
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/core/exchange.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/core/topology.hpp"
#include "fdpe/net/protocol.hpp"

namespace fdpe::net {

/// A clock that moves only when told to.
class ManualClock {
 public:
  TimePoint now() const { return now_; }
  /// Moves forward to t (never backwards).
  void advance_to(TimePoint t) {
    if (t > now_) now_ = t;
  }
  void advance(double seconds) {
    now_ += std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  }

 private:
  TimePoint now_ = TimePoint{} + std::chrono::hours(1);
};

/// One fault rule. A message matches when its sender, receiver, kind and (for vectors) round
/// match (-1 = any); the rule then applies to the next `count` matching messages.
struct Fault {
  enum class Action {
    kDrop,       ///< never delivered
    kDuplicate,  ///< delivered twice
    kHold,       ///< delivered late: once the receiver has collected `release_after_round`, or at
                 ///< `release_after_s` from now (whichever is set; a held message may then be stale)
    kCorrupt,    ///< the lowest bit of phi[0] flipped (a vector that differs from what was sent before)
  };
  Action action = Action::kDrop;
  int from = -1;
  int to = -1;
  MessageKind kind = MessageKind::kVector;
  std::int64_t round = -1;
  int count = 1;
  std::int64_t release_after_round = -1;
  double release_after_s = -1.0;
  /// Each matching message is hit with this probability (the network's seeded generator); a
  /// message not hit does not use up `count` and may match a later rule. 1 = every one.
  double probability = 1.0;
};

class MemoryNetwork {
 public:
  struct Options {
    ProtocolOptions protocol;
    std::string run_id = "memory";
    std::uint64_t fingerprint = 1;
    double liveliness_lease_s = 5.0;  ///< a killed or frozen agent's neighbours see it lost after this long
    std::uint64_t seed = 1;           ///< for Fault::probability
  };

  /// The agents and edges of `graph`; every message of `dim` doubles; rounds of `schedule`.
  MemoryNetwork(const core::Graph& graph, int dim, core::RoundSchedule schedule, Options options);
  ~MemoryNetwork();
  MemoryNetwork(const MemoryNetwork&) = delete;
  MemoryNetwork& operator=(const MemoryNetwork&) = delete;

  /// Starts agent k's process (again): a new endpoint with a larger incarnation, optionally
  /// restored from the exchange part of a checkpoint. The previous endpoint of k, if any, must be
  /// killed or gone. The reference stays valid until k is connected again or the network is gone.
  core::NeighbourExchange& connect(int k, const PeerProtocol::State* restored = nullptr);
  /// SIGKILL of agent k: nothing more from it, messages to it are lost; its neighbours see its
  /// liveliness lapse liveliness_lease_s later.
  void kill(int k);
  /// SIGSTOP of agent k for `seconds`: the test does not step it meanwhile; messages to it wait;
  /// if longer than the lease its neighbours see it lost, then back (the same incarnation).
  void freeze(int k, double seconds);
  /// Agent k's liveliness lapses as `observer` sees it, now, and never comes back, while k runs
  /// and its messages still arrive (Fast DDS on a starved host: seen at K=100 on 2 cores).
  void lose_liveliness(int observer, int k);
  /// A clean exit of agent k (its endpoints removed): neighbours see it leave at once.
  void leave(int k);
  /// Agent k's thread hangs while its process lives: the test does not step it, nothing comes
  /// from it, and its liveliness never lapses (only the neighbours' silence timeout can tell).
  void hang(int k);
  void add_fault(const Fault& f) { faults_.push_back(f); }

  ManualClock& clock() { return clock_; }
  /// The protocol of agent k's latest endpoint: the running one, or the one killed or departed
  /// last (for inspection after the fact). REQUIRES connect(k) was called.
  PeerProtocol& protocol(int k);
  bool connected(int k) const;
  /// True when agent k is frozen now.
  bool frozen(int k) const;
  /// The earliest time after now() at which something is due: a running, unfrozen endpoint's
  /// deadline, a freeze's end, a held message's release, a liveliness change. TimePoint::max()
  /// when nothing is.
  TimePoint next_event() const;
  /// Messages delivered, dropped, duplicated, held, corrupted so far.
  struct Stats {
    std::uint64_t delivered = 0, dropped = 0, duplicated = 0, held = 0, corrupted = 0;
  };
  const Stats& stats() const { return stats_; }

 private:
  class Endpoint;
  struct Envelope {
    int to;
    PeerMessage m;
    std::int64_t release_round = -1;
    TimePoint release_at = TimePoint::max();
  };
  struct Event {
    TimePoint at;
    int observer;   ///< the neighbour that sees it
    int agent;      ///< the agent it is about
    std::uint64_t incarnation;
    bool alive;
  };
  void route(int from, const PeerMessage& m);
  void deliver(int k);  ///< due events and messages for agent k
  friend class Endpoint;

  core::Graph graph_;
  int dim_;
  core::RoundSchedule schedule_;
  Options options_;
  ManualClock clock_;
  std::vector<std::unique_ptr<Endpoint>> endpoints_;  ///< current endpoint per agent (null = not running)
  std::vector<std::unique_ptr<Endpoint>> graveyard_;  ///< killed or departed endpoints (runners may still refer to them)
  std::vector<Endpoint*> latest_;                     ///< agent k's latest endpoint, running or not
  std::vector<std::uint32_t> restarts_;
  std::vector<TimePoint> frozen_until_;
  std::vector<std::deque<PeerMessage>> inbox_;
  std::vector<Envelope> held_;
  std::vector<Event> events_;
  std::vector<Fault> faults_;
  Stats stats_;
  core::Rng rng_;  ///< Fault::probability draws
};

}  // namespace fdpe::net
