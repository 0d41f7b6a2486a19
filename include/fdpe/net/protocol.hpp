#pragma once
// The agent-to-agent protocol, independent of the transport: handshake (start barrier), the
// exchange of combine vectors with re-requests, rejoin of a restarted or frozen neighbour,
// replay checks, failure propagation and the end barrier. docs/dds.md ("Rejoin protocol")
// describes it with its bounds. fdpe_dds carries it over Fast DDS; net::MemoryNetwork carries it
// in memory with injected faults and an injected clock, so that every timeout and restart path
// is tested deterministically in one process.
//
// It is sans-I/O: inputs are the messages and liveliness events the transport delivers, and the
// time, passed in; outputs are the messages it hands to PeerTransport::send and the statuses it
// returns. It never blocks and never reads a clock. It logs through fdpe::runtime (one JSON
// object per line).
//
// Thread safety: none. One thread (the agent's) calls every member.
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <string>
#include <vector>

#include "fdpe/core/exchange.hpp"
#include "fdpe/net/round_buffer.hpp"

namespace fdpe::net {

using Clock = std::chrono::steady_clock;
using TimePoint = Clock::time_point;

enum class MessageKind : std::uint8_t {
  kVector = 0,  ///< a combine vector phi for one round
  kHello = 1,   ///< a state announcement: identity, phase, position, what the sender knows of us
  kResend = 2,  ///< "re-send your vectors from this round on" to one neighbour
};

enum class PeerPhase : std::uint8_t {
  kStarting = 0,  ///< in its start barrier (handshake)
  kRunning = 1,   ///< computing rounds
  kFinished = 2,  ///< every round computed; waiting in its end barrier
  kFailed = 3,    ///< stopped for good (a neighbour lost, divergence, ...): do not wait for it
};

const char* to_string(MessageKind k);
const char* to_string(PeerPhase p);

/// What a hello says about one of the sender's neighbours.
struct PeerRef {
  int agent = -1;
  std::uint64_t incarnation = 0;
  PeerPhase phase = PeerPhase::kStarting;
};

/// One protocol message, as the transport carries it (the IDL type fdpe::wire::CombineMessage).
struct PeerMessage {
  MessageKind kind = MessageKind::kVector;
  int agent = -1;                 ///< the sender
  std::string run_id;             ///< the swarm's run_id; other runs are rejected
  std::uint64_t incarnation = 0;  ///< the sender process: a restart has a larger one
  /// vector: its round; hello: the sender's position (the next round it will publish; its
  /// schedule's rounds() once finished); resend: the first round wanted. The receiver numbers by
  /// this (core::RoundSchedule::index): the tag names the same round for people and logs.
  std::int64_t round = -1;
  core::IterationTag tag;
  std::vector<double> phi;        ///< vector: 2M entries
  std::uint64_t fingerprint = 0;  ///< hello: the sender's configuration fingerprint
  PeerPhase phase = PeerPhase::kStarting;  ///< hello
  int target = -1;                ///< resend: the neighbour asked (-1: every neighbour)
  int cause = -1;                 ///< hello with kFailed: the agent whose loss made the sender fail
  std::vector<PeerRef> heard;     ///< hello: the sender's neighbours as it knows them
  bool lockstep = false;          ///< hello: the sender runs the lockstep combine protocol (ProtocolOptions::lockstep)
  bool repeat = false;            ///< vector: a re-send (retransmission or replay), not the first send
  std::uint32_t protocol = 0;     ///< hello: the sender's kProtocolVersion
  std::string software;           ///< hello: the sender's build, "fdpe 0.1.0 (commit ...)"
};

/// Where the protocol's messages go: every neighbour of the agent (the transport's graph edges).
/// Delivery may lose, duplicate, delay or reorder messages; the protocol copes.
class PeerTransport {
 public:
  virtual ~PeerTransport() = default;
  virtual void send(const PeerMessage& m) = 0;
};

/// The version of the combine protocol: what the hellos, vectors and re-requests mean and how
/// they travel (idl/fdpe.idl). Neighbours that speak different ones refuse each other at the
/// handshake (protocol_mismatch, exit 2). Raise it with every change that two builds would
/// disagree on.
inline constexpr std::uint32_t kProtocolVersion = 1;

/// Who this agent is.
struct PeerIdentity {
  int agent = -1;
  std::string run_id;
  std::uint64_t incarnation = 0;  ///< larger on every restart of the same agent (see make_incarnation)
  std::uint64_t fingerprint = 0;  ///< of the configuration that determines the bits
  std::uint32_t protocol = kProtocolVersion;  ///< what this agent speaks (another value only in tests)
  std::string software{};         ///< this agent's build, for the message that refuses another protocol
};

/// An incarnation number: the restart count in the high 32 bits (so that a restart always
/// compares greater), random bits below (so that two processes never share one).
std::uint64_t make_incarnation(std::uint32_t restart_count, std::uint32_t random_bits);

/// Timeouts and sizes. Defaults are those of DdsConfig (docs/config.md).
struct ProtocolOptions {
  double start_timeout_s = 120.0;   ///< start barrier: every neighbour heard us and we heard it
  double silence_timeout_s = 30.0;  ///< a live neighbour whose vector we wait for, silent this long
  double rejoin_timeout_s = 60.0;   ///< a neighbour whose liveliness lapsed (or that left unfinished) may come back this long
  double end_timeout_s = 30.0;      ///< a finished neighbour that does not confirm our finish this long
  double log_interval_s = 2.0;      ///< "waiting" lines while waiting
  double hello_interval_s = 0.5;    ///< re-announcements while a handshake or barrier is incomplete, keepalives while waiting
  double resend_after_s = 1.0;      ///< first re-request of a missing vector; then doubling, at most 8x
  std::int64_t retention = 92;      ///< rounds of own and received vectors kept for replays (3 x checkpoint interval + 2)
  std::int64_t replay_batch = 16;   ///< rounds re-sent per request
  /// The lockstep combine protocol (dds.combine_protocol: lockstep, docs/dds.md): vectors travel
  /// best-effort, so their loss is repaired here. A wait for neighbour vectors (collect, or an end
  /// barrier with an unfinished neighbour) that lasts longer than the retransmission timeout
  /// re-sends this agent's last two vectors; the timeout doubles while the same wait goes on.
  /// Hellos and re-requests still travel reliably (the transport's job). Off: the transport
  /// repairs every loss (RELIABLE), and nothing is re-sent unasked.
  bool lockstep = false;
  /// The retransmission timeout adapts to the measured round time (from one collected round to
  /// the next): a factor (from retransmit_factor up, below) x the shortest of the last 32
  /// measured rounds, at most twice the longest of them, within these bounds;
  /// retransmit_initial_s before the first measured round. The shortest, not a smoothed
  /// mean (TCP's RFC 6298 estimator was tried first): in a lockstep swarm a loss anywhere in the
  /// neighbourhood slows every round near it, so under loss the mean round time includes the
  /// repairs, and a timeout from it grows with every loss (measured at 20% loss over 10 hosts:
  /// 52 iterations/s per agent with the mean, docs/benchmarks.md). Only a too short sample can
  /// harm a shortest-of estimator: a round up to one that a neighbour's re-sent or replayed
  /// vector completed is not measured (catching up on a replay batch takes compute time only).
  /// Rounds with a re-send of our own are measured: they are long, and leaving them out would
  /// keep the initial timeout for ever when every round is longer than it.
  double retransmit_factor = 2.0;
  /// The factor adapts between retransmit_factor and this (docs/dds.md): a round whose timer
  /// fired but whose vectors all came as first copies (nothing lost on the way to us: the round
  /// was slow) multiplies it by 1.25; a round that a re-sent vector completed (a loss) halves
  /// it. On a CPU-bound host (K=30 or 100 on 2 cores) the shortest round is an agent's compute
  /// time, round times spread far beyond twice it, and with a fixed factor nearly every round
  /// re-sent without any loss.
  double retransmit_factor_max = 512.0;
  double retransmit_min_s = 0.002;
  /// The floor on a quiet link instead: before any repair, and once retransmit_quiet_after_s
  /// pass without one (a repair: a round that a re-sent vector completed, or a neighbour's
  /// re-request). On a clean link a round ends long before its timer. A timer due sooner than
  /// the kernel's next scheduler tick (4 ms at Debian's HZ=250) is the CPU's earliest, so the
  /// kernel reprograms the CPU's timer when the wait starts and again when a vector ends it
  /// early; on a VM each reprogramming is a trap to the hypervisor (its share of the K=2 round:
  /// docs/dds.md, "What lockstep costs and gains"). The first loss after a quiet spell waits up
  /// to this long, the next ones retransmit_min_s again.
  double retransmit_quiet_min_s = 0.010;
  double retransmit_quiet_after_s = 1.0;
  double retransmit_max_s = 1.0;
  double retransmit_initial_s = 0.05;
};

/// Cumulative counters (docs/dds.md lists them).
struct ProtocolCounters {
  std::uint64_t published = 0;       ///< own vectors sent (first sends)
  std::uint64_t accepted = 0;        ///< neighbour vectors buffered for their round
  std::uint64_t duplicates = 0;      ///< dropped: received before with the same bits
  std::uint64_t stale = 0;           ///< dropped: older than the retention
  std::uint64_t outside_window = 0;  ///< dropped: further ahead than the sender can be
  std::uint64_t rejected = 0;        ///< dropped: malformed, not a neighbour, other run, old incarnation
  std::uint64_t replay_mismatches = 0;  ///< a re-sent vector differed from the one received before
  std::uint64_t resend_requests = 0;    ///< re-requests this agent sent
  std::uint64_t replayed = 0;           ///< own vectors re-sent on request or to a rejoining neighbour
  std::uint64_t hellos = 0;             ///< hellos sent
  std::uint64_t rejoins = 0;            ///< neighbours seen coming back with a new incarnation
  std::uint64_t retransmitted = 0;      ///< lockstep: own vectors re-sent because a wait exceeded the timeout
  std::uint64_t retransmit_timeouts = 0;  ///< lockstep: waits that exceeded the retransmission timeout (each re-send)
  std::uint64_t unrepaired_timeouts = 0;  ///< lockstep: rounds that raised the re-send factor (fired, nothing lost)
};

/// One agent's protocol endpoint.
class PeerProtocol {
 public:
  /// REQUIRES: neighbours ascending and unique, not containing self.agent; dim >= 1; a
  /// non-empty schedule. Throws core::InvalidArgument otherwise.
  PeerProtocol(PeerIdentity self, std::vector<int> neighbours, int dim, core::RoundSchedule schedule,
               ProtocolOptions options, PeerTransport& transport);

  // ---- Inputs from the transport -------------------------------------------------------------
  /// A message from a neighbour (any kind). Checks it (run_id, sender, incarnation, length,
  /// finiteness, tag, window, replay) and updates the state; may send replies.
  void on_message(const PeerMessage& m, TimePoint now);
  /// The liveliness of a neighbour's process (incarnation) lapsed or came back.
  void on_liveliness(int agent, std::uint64_t incarnation, bool alive, TimePoint now);
  /// A neighbour's process (incarnation) removed its endpoints: it exited.
  void on_left(int agent, std::uint64_t incarnation, TimePoint now);

  // ---- The agent's session, as core::NeighbourExchange (never kPending for "blocking") ---------
  /// Start barrier at round `resume` (0..rounds; rounds = every round done). kOk once every
  /// neighbour's current incarnation heard ours and we heard it (at once when resume == rounds:
  /// the end barrier does the rest); kPending before; kTimeout after start_timeout_s; kPeerLost
  /// when a neighbour failed; kFailed on a configuration mismatch, or when a neighbour is further
  /// ahead than it can replay to us (failure() says which). Call again (same resume) while kPending.
  core::ExchangeStatus start(std::int64_t resume, TimePoint now);
  /// Sends this agent's vector for `round` (the next round after the last one published).
  void publish(std::int64_t round, const std::vector<double>& phi, TimePoint now);
  /// The neighbours' vectors for `round` (rounds are collected in order). kOk: `out` points at
  /// them (valid until the next call). kPending: not yet. kTimeout: a live neighbour stayed
  /// silent for silence_timeout_s. kPeerLost: a neighbour failed, or was lost longer than
  /// rejoin_timeout_s. kFailed: a replay mismatch or configuration mismatch was seen.
  core::ExchangeStatus collect(std::int64_t round, TimePoint now, const std::vector<const double*>*& out);
  /// End barrier: kOk once every neighbour finished and confirmed our finish (or left after
  /// finishing); kPending before; kPeerLost / kTimeout as for collect().
  core::ExchangeStatus finish(TimePoint now);
  /// This agent stops for good (diverged, or failed because of `cause`, -1 for itself): tells the
  /// neighbours, so that they stop waiting for it.
  void abandon(int cause, TimePoint now);
  /// Run `run` ends after `epochs` epochs (the stopping rule decided it): the rounds after it are
  /// numbered from there (core::RoundSchedule::end_run_at).
  void end_run_at(std::uint32_t run, std::int64_t epochs);

  /// The latest time at which the agent should call again if nothing arrives (a timeout, a
  /// re-announcement or a re-request falls due). TimePoint::max() when nothing is scheduled.
  TimePoint next_deadline() const { return next_deadline_; }

  // ---- Checkpoints ---------------------------------------------------------------------------
  /// What a restart needs of this endpoint: own vectors (to serve neighbours' replays) and
  /// received ones (to check theirs), for the retention window before the current round.
  struct State {
    std::int64_t sent_first = 0;                 ///< round of sent[0]
    std::vector<std::vector<double>> sent;       ///< own vectors, contiguous rounds
    struct Lane {
      int agent = -1;
      std::int64_t first = 0;                    ///< round of rounds[0]
      std::vector<std::vector<double>> rounds;   ///< empty entries = not kept
    };
    std::vector<Lane> received;
  };
  /// REQUIRES: between rounds (after a collect, before the next publish).
  State save() const;
  /// The same into `into`, whose vectors are reused: a state saved before (and written out)
  /// takes the next checkpoint's retained rounds without allocating one vector per round, which
  /// the agent's thread would otherwise pay inside the round (3 x the checkpoint interval vectors
  /// per lane). `into` ends equal to what save() returns.
  void save(State& into) const;
  /// Restores a saved state. REQUIRES: before the first start(); the state of this agent. Throws
  /// core::InvalidArgument for a state save() cannot have written: vectors of another length, or
  /// rounds outside 0..schedule.rounds().
  void restore(State s);

  // ---- Observation ---------------------------------------------------------------------------
  const ProtocolCounters& counters() const { return counters_; }
  /// The agent named by the last kPeerLost / kTimeout / kFailed (the lost neighbour, the one a
  /// failed neighbour blamed, or the one whose messages were refused), -1 if none.
  int lost_agent() const { return lost_agent_; }
  /// Why the last kFailed.
  enum class Failure { kNone, kReplayMismatch, kConfigMismatch, kProtocolMismatch, kOutOfReach };
  Failure failure() const { return failure_; }
  const PeerIdentity& identity() const { return self_; }
  const std::vector<int>& neighbours() const { return neighbours_; }
  PeerPhase phase() const { return phase_; }
  /// Lockstep: the current retransmission timeout (from the measured round time), in seconds.
  /// retransmit_min_s, or on a quiet link retransmit_quiet_min_s, bounds it from below.
  double retransmit_timeout_s() const;
  double retransmit_factor() const { return retransmit_factor_; }  ///< the adaptive factor, now

 private:
  struct Peer {
    int agent = -1;
    std::uint64_t incarnation = 0;  ///< 0 = never heard
    PeerPhase phase = PeerPhase::kStarting;
    int cause = -1;
    bool heard_us = false;        ///< its latest hello lists our incarnation
    bool saw_our_finish = false;  ///< ... as finished
    bool alive = true;            ///< its process's liveliness
    bool left = false;            ///< its process removed its endpoints
    std::int64_t position = -1;   ///< the round it is at (from its hello)
    std::int64_t latest = -1;     ///< the latest round of its vectors we received
    TimePoint last_heard{};       ///< any message from the current incarnation
    TimePoint lost_since{};       ///< when alive/left went bad
    TimePoint rejoined_at{};
    std::int64_t req_round = -1;  ///< the round whose re-request timer runs
    bool req_sent = false;
    TimePoint next_request{};
    double backoff_s = 0.0;
    std::int64_t pushed_from = -1;  ///< we pushed our retained vectors from this round to this incarnation
    std::int64_t last_served = -1;
    TimePoint last_served_at{};
  };

  Peer* peer(int agent);
  void adopt(Peer& p, std::uint64_t incarnation, TimePoint now);
  void on_vector(Peer& p, const PeerMessage& m, TimePoint now);
  void on_hello(Peer& p, const PeerMessage& m, TimePoint now);
  void on_resend(Peer& p, const PeerMessage& m, TimePoint now);
  void reject(const char* reason, const PeerMessage& m, const char* detail = nullptr);
  void send_hello(TimePoint now);
  /// Sends a hello if one is owed, or if `periodic` and hello_interval_s passed since the last.
  void flush_hello(TimePoint now, bool periodic);
  void replay(Peer& p, std::int64_t from, TimePoint now);
  /// Sends own retained vectors of rounds [from, end) again, marked repeat; returns how many.
  /// REQUIRES: sent_first_ <= from, end <= sent_end().
  std::uint64_t resend(std::int64_t from, std::int64_t end);
  /// kPeerLost if a neighbour in `who` failed or was lost beyond the rejoin timeout (logs it).
  core::ExchangeStatus check_lost(const std::vector<int>& who, TimePoint now, const char* waiting_for);
  core::ExchangeStatus give_up(core::ExchangeStatus s, int agent, int cause, TimePoint now);
  void schedule(TimePoint t) {
    if (t < next_deadline_) next_deadline_ = t;
  }
  void maybe_log_waiting(const char* what, const std::vector<int>& missing, TimePoint now);
  std::int64_t sent_end() const { return sent_first_ + static_cast<std::int64_t>(sent_.size()); }
  /// Lockstep: re-sends the last two own vectors when the current wait has lasted past the
  /// retransmission timer (then doubles it), and schedules the next check.
  void maybe_retransmit(TimePoint now);
  /// Lockstep: a round was collected at `now`; feeds the round-time estimator.
  void round_done(TimePoint now);
  /// Lockstep: a loss was repaired at `now`; the timeout's floor is retransmit_min_s for a while.
  void note_repair(TimePoint now) {
    repairing_ = true;
    last_repair_ = now;
  }
  core::IterationTag tag_of(std::int64_t round) const;

  PeerIdentity self_;
  std::vector<int> neighbours_;
  int dim_;
  core::RoundSchedule schedule_;
  ProtocolOptions opt_;
  PeerTransport& transport_;
  std::vector<Peer> peers_;
  RoundBuffer buffer_;

  PeerPhase phase_ = PeerPhase::kStarting;
  bool started_ = false;
  Failure failure_ = Failure::kNone;  ///< an integrity or configuration error was seen
  int failed_agent_ = -1;
  std::int64_t resume_ = 0;
  std::int64_t floor_ = -1;      ///< the round being collected
  TimePoint started_at_{};
  TimePoint wait_since_{};       ///< when the current wait (barrier or round) began
  TimePoint next_log_{};
  TimePoint last_hello_{};
  bool hello_owed_ = false;
  bool any_hello_sent_ = false;
  TimePoint next_deadline_ = TimePoint::max();
  // Lockstep retransmission: an adaptive multiple of the shortest recent round.
  static constexpr std::size_t kRoundWindow = 32;
  std::vector<double> round_samples_;  ///< the last kRoundWindow measured round times (a ring)
  std::size_t round_next_ = 0;         ///< where the next sample goes
  TimePoint last_round_done_{};   ///< when the previous round was collected
  bool have_round_done_ = false;
  std::int64_t repeated_upto_ = -1;  ///< the latest round of an accepted re-sent vector (Karn, below)
  std::int64_t retransmit_round_ = -1;  ///< the wait the timer belongs to: the round collected, rounds() for the end barrier
  TimePoint next_retransmit_{};
  double retransmit_interval_s_ = 0.0;
  double retransmit_factor_ = 0.0;       ///< the adaptive factor (ProtocolOptions::retransmit_factor_max)
  bool fired_ = false;                   ///< the current wait's timer fired
  bool repairing_ = false;               ///< a repair within retransmit_quiet_after_s (the 2 ms floor)
  TimePoint last_repair_{};
  std::deque<std::vector<double>> sent_;  ///< own vectors of rounds [sent_first_, sent_end())
  std::int64_t sent_first_ = 0;
  State restored_;
  bool have_restored_ = false;
  int lost_agent_ = -1;
  ProtocolCounters counters_;
  /// Rejections per reason, for the log's rate limit: each reason gets its own burst, so a flood
  /// of one kind does not hide the first samples of another.
  std::map<std::string, std::uint64_t> rejected_by_reason_;
};

}  // namespace fdpe::net
