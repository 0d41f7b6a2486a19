#pragma once
// The results journal of one agent (<state_dir>/results.journal): every theta the agent records
// (each run's initial theta, one per epoch, the last one of a diverged run), appended as it
// goes. A checkpoint then names how many records are its own and the hash chain value after the
// last of them, so that its size does not grow with the epochs: a run of 10 000 epochs writes
// the same small checkpoint every epoch, and the history is written once.
//
// File: a 16-byte header ("FDPERJ01", then 8 zero bytes), then records
//   u32 run, u32 index (0 = the run's initial theta), u32 length, u32 zero, length f64, u64 chain
// little-endian, where chain_i = the first 8 bytes of SHA-256(chain_{i-1} as 8 little-endian
// bytes || the record's bytes before its chain), read as a little-endian u64, and
// chain_0 = 0. The chain covers everything before it: a flipped bit, a lost record or another
// agent's journal (other thetas) all show at the checkpoint's count. The chain is not seeded
// with the agent's identity: a foreign journal with the very same thetas would pass, and would
// give the very same results.
//
// append() keeps the records in memory and flush() writes them in one write(): an epoch at K=2
// lasts about 1 ms, and a write() per epoch was a measurable share of the lockstep round
// (docs/dds.md, "What lockstep costs and gains"). The agent flushes before each checkpoint it
// builds, which names only written records; records after the newest checkpoint are recomputed
// on a restart anyway (replay() cuts them).
//
// Thread safety: append(), flush(), reset(), records(), chain() and replay() from one thread (the
// agent's); sync() from any thread (the checkpoint writer calls it before each checkpoint it
// writes, and it makes durable what flush() wrote before).
#include <cstdint>
#include <filesystem>
#include <memory>
#include <vector>

#include "fdpe/report/agent_results.hpp"

namespace fdpe::agent {

class ResultsJournal {
 public:
  /// Opens or creates the file (an empty or missing file gets a header). Throws
  /// std::runtime_error naming the path when it cannot open it.
  explicit ResultsJournal(std::filesystem::path file);
  ~ResultsJournal();
  ResultsJournal(const ResultsJournal&) = delete;
  ResultsJournal& operator=(const ResultsJournal&) = delete;

  /// Reads the first `count` records into `runs` (one per configured run, theta_per_epoch
  /// empty), checks that they follow each other and that the chain after them is `chain`, then
  /// cuts the file after them. Throws core::StateError naming the file (and the record) when
  /// the journal holds fewer intact records, they are out of order, or the chain differs.
  void replay(std::uint64_t count, std::uint64_t chain, std::vector<report::AgentRunResult>& runs);
  /// Empties the journal (a session that starts from its beginning).
  void reset();
  /// Appends one record to those not yet written (flush() writes them; so does append() itself
  /// once they hold kFlushBytes). Throws std::runtime_error on a write error, std::logic_error
  /// before replay() or reset().
  void append(std::uint32_t run, std::uint32_t index, const std::vector<double>& theta);
  /// Writes the appended records (not yet synced). Throws std::runtime_error.
  void flush();
  /// Makes every record that flush() wrote durable (fdatasync). Throws std::runtime_error.
  void sync();
  /// Appended records that flush() has not yet written.
  std::uint64_t unwritten() const { return unwritten_; }

  static constexpr std::size_t kFlushBytes = 64 * 1024;

  std::uint64_t records() const { return records_; }
  std::uint64_t chain() const { return chain_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  void truncate_to(std::uint64_t bytes);
  std::filesystem::path path_;
  int fd_ = -1;
  std::uint64_t records_ = 0;
  std::uint64_t chain_ = 0;
  std::uint64_t bytes_ = 0;  ///< the file's length as this object wrote it
  std::vector<std::uint8_t> pending_;  ///< records appended, not yet written
  std::uint64_t unwritten_ = 0;        ///< how many records pending_ holds
  struct Digest;                       ///< a SHA-256 context, made once (OpenSSL)
  std::unique_ptr<Digest> digest_;
  bool ready_ = false;       ///< replay() or reset() positioned the file
  bool header_ok_ = false;
};

}  // namespace fdpe::agent
