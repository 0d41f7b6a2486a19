#pragma once
// The receive side of one agent's exchange, independent of any transport: which neighbour
// vectors are in for the round being collected, which arrived early, which are stale or
// duplicates, and what was received before (kept to check replays after a neighbour restarts).
// Rounds are numbered as core::RoundSchedule numbers them. Used by net::PeerProtocol, hence by
// the DDS exchange and by the in-memory fault-injecting network alike.
#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

namespace fdpe::net {

/// What offer() did with a vector.
enum class Admission {
  kAccepted,        ///< kept for its round
  kDuplicate,       ///< same (round, sender) and the same bits as a vector already received: dropped
  kReplayMismatch,  ///< same (round, sender) as a vector received before, different bits: an integrity error
  kStale,           ///< older than anything still kept: dropped, unverifiable
  kOutsideWindow,   ///< later than the sender can legitimately be: dropped (counted)
  kUnknownSender,   ///< not one of the senders
  kWrongLength,     ///< not dim entries
};

const char* to_string(Admission a);

/// REQUIRES for every member: one thread (the agent's).
///
/// Window. The buffer collects round floor() (set by collect()). A sender can legitimately be at
/// most `ahead` rounds past the floor (in lockstep, a neighbour publishes round r + 1 only after
/// collecting our round r, so `ahead` = 1), except when it replays rounds this agent asked for
/// (open()): then up to the round given there. Anything later is kOutsideWindow. So the buffer
/// never holds more than (ahead + the opened range + 1) vectors per sender, whatever arrives.
///
/// Retention. Vectors of the last `retention` collected rounds are kept per sender, so that a
/// vector that arrives again (a neighbour that restarted from its checkpoint recomputes and
/// re-sends what it sent before) is compared bit for bit: the same bits are a kDuplicate, other
/// bits a kReplayMismatch. Older rounds are kStale.
class RoundBuffer {
 public:
  /// `senders` ascending and unique; dim >= 1; retention >= 0; ahead >= 1.
  RoundBuffer(std::vector<int> senders, int dim, std::int64_t retention, std::int64_t ahead = 1);

  /// Takes a sender's vector for `round` (the pointer's `n` doubles are copied).
  Admission offer(int sender, std::int64_t round, const double* phi, std::size_t n);

  /// Lets `sender` deliver rounds up to `last` (inclusive), beyond the normal window, e.g. a replay
  /// this agent requested after restarting. Never narrows an earlier open().
  void open(int sender, std::int64_t last);

  /// Makes `round` the one being collected: rounds between the old floor and `round` become
  /// retained (their pending vectors move to the retention, as if collected). REQUIRES round >=
  /// floor(). Returns true when every sender's vector for `round` is in.
  bool seek(std::int64_t round);
  /// True when every sender's vector for floor() is in.
  bool complete() const;
  /// The senders whose vector for floor() is missing, ascending.
  std::vector<int> missing() const;
  /// Hands out the floor's vectors in sender order: position i is senders()[i]'s vector, valid
  /// until the next call that changes the buffer. REQUIRES complete(). The floor's vectors stay
  /// in the buffer (retained) until the floor moves past `retention`.
  const std::vector<const double*>& take();

  /// Sets the floor without retaining anything, e.g. when a session resumes at `round`.
  void reset(std::int64_t round);

  /// The retained vector of `sender` for `round`, or null (for checkpoints and tests).
  const std::vector<double>* find(int sender, std::int64_t round) const;
  /// Restores a retained vector (after a restart, from a checkpoint). REQUIRES round < floor().
  void retain(int sender, std::int64_t round, std::vector<double> phi);

  std::int64_t floor() const { return floor_; }
  const std::vector<int>& senders() const { return senders_; }
  int dim() const { return dim_; }
  std::int64_t retention() const { return retention_; }
  /// The latest round the sender may deliver now (floor + ahead, or what open() allowed).
  std::int64_t window_end(int sender) const;

 private:
  struct Slot {
    std::int64_t round = -1;
    std::vector<double> phi;  ///< empty = nothing received for `round`
  };
  /// Per sender: the vectors of rounds [floor - retention, window end], by round.
  struct Lane {
    std::deque<Slot> slots;      ///< slots[0] holds round `first`, contiguous rounds
    std::int64_t first = 0;
    std::int64_t opened = -1;    ///< open() limit
  };
  int index_of(int sender) const;
  Slot* slot(Lane& lane, std::int64_t round);
  const Slot* slot(const Lane& lane, std::int64_t round) const;
  void trim(Lane& lane);

  std::vector<int> senders_;
  int dim_;
  std::int64_t retention_;
  std::int64_t ahead_;
  std::int64_t floor_ = 0;
  std::vector<Lane> lanes_;
  std::vector<const double*> out_;
};

}  // namespace fdpe::net
