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
// Thread safety: append(), reset(), records(), chain() and replay() from one thread (the agent's);
// sync() from any thread (the checkpoint writer calls it before each checkpoint it writes).
#include <cstdint>
#include <filesystem>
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
  /// Appends one record (written, not yet synced). Throws std::runtime_error on a write error,
  /// std::logic_error before replay() or reset().
  void append(std::uint32_t run, std::uint32_t index, const std::vector<double>& theta);
  /// Makes every appended record durable (fdatasync). Throws std::runtime_error.
  void sync();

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
  bool ready_ = false;       ///< replay() or reset() positioned the file
  bool header_ok_ = false;
};

}  // namespace fdpe::agent
