#pragma once
// Durable, verified checkpoints in an agent's state directory. The payload is opaque bytes (the
// agent's serialised state); the store only guarantees that what load_latest() returns is
// exactly what one save() stored, and never silently something else.
//
// File format (version 1), all integers little-endian, file "checkpoint-<generation>.bin" with
// the generation as 20 zero-padded decimal digits (e.g. checkpoint-00000000000000000007.bin):
//
//   offset  size  field
//        0     8  magic "FDPECKPT" (ASCII, no terminator)
//        8     4  format version, u32 = 1
//       12     4  flags, u32 = 0 (no flag is defined in version 1)
//       16     8  generation, u64 (equals the number in the file name)
//       24     8  payload length L, u64
//       32    32  SHA-256 of bytes [0, 32) followed by the payload
//       64     L  payload
//
// The file is exactly 64 + L bytes long. Each file is written with write_file_durably()
// (temporary + fsync + rename + folder fsync), so a crash leaves either the complete new file or
// none, plus possibly a leftover "checkpoint-*.bin.tmp.*" temporary, which is ignored and removed.
//
// TEST-ONLY fault hook: the environment variable FDPE_TEST_KILL_IN_CHECKPOINT="<n>:<point>"
// makes the n-th save() call of this process (1-based, counted over every CheckpointStore)
// raise(SIGKILL) at <point>:
//   mid_write      half of the file's bytes are in the temporary (temporary not fsynced)
//   before_rename  the temporary is complete and fsynced, not renamed
//   after_rename   renamed over the target, folder not yet fsynced, older files not yet pruned
// It is read once per process (at the first CheckpointStore construction); unset or empty means
// no effect; a malformed value makes the constructor throw std::invalid_argument naming the
// variable. Production deployments must never set it.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace fdpe::runtime {

/// Why a checkpoint file was not used.
enum class CheckpointDefect {
  kTruncated,           ///< "truncated": shorter than its header or its declared payload
  kBadMagic,            ///< "bad_magic": does not start with "FDPECKPT"
  kUnsupportedVersion,  ///< "unsupported_version": a format version or flags this build can't read
  kChecksumMismatch,    ///< "checksum_mismatch": SHA-256 differs (or bytes after the payload)
  kGenerationMismatch,  ///< "generation_mismatch": header generation differs from the file name
  kUnreadable,          ///< "unreadable": open/read failed (detail has strerror)
};

/// The stable lower-case name listed above (for logs and tests).
const char* to_string(CheckpointDefect defect);

struct RejectedCheckpoint {
  std::filesystem::path path;
  CheckpointDefect reason;
  std::string detail;  ///< one human-readable line, e.g. "file is 40 bytes, header needs 64"
};

struct Checkpoint {
  std::uint64_t generation = 0;
  std::vector<std::uint8_t> payload;
  std::filesystem::path path;
};

struct LoadResult {
  std::optional<Checkpoint> checkpoint;  ///< the newest valid checkpoint; empty if none is valid
  /// Every file tried and rejected, newest first. Files older than the returned checkpoint are
  /// not examined and therefore not listed.
  std::vector<RejectedCheckpoint> rejected;
  /// Leftover temporaries found and removed (crash during a save); informational.
  std::vector<std::filesystem::path> removed_temporaries;
};

/// Checks the bytes of one checkpoint file exactly as load_latest() checks each file it reads:
/// header, version and flags, declared length, SHA-256, trailing bytes, and that the header's
/// generation is `expected_generation` (the one in the file name). Returns the defect (with
/// `path` in it, which only names the file) or nullopt when the bytes are a valid checkpoint; then
/// *out (when not null) holds its generation, payload and `path`. Never throws for any content
/// (std::runtime_error only when OpenSSL fails). Thread-safe (no shared state).
std::optional<RejectedCheckpoint> verify_checkpoint_bytes(const std::filesystem::path& path,
                                                          const std::vector<std::uint8_t>& bytes,
                                                          std::uint64_t expected_generation, Checkpoint* out);

/// File name of a generation: "checkpoint-<20 digits>.bin".
std::string checkpoint_file_name(std::uint64_t generation);

/// The checkpoints of one state directory.
///
/// REQUIRES: `dir` exists and this process owns it exclusively (hold a StateDirLock on it for the
/// store's lifetime); the store itself takes no lock.
/// Errors: a bad checkpoint file is never an exception (it is reported in LoadResult::rejected);
/// std::runtime_error is thrown only for I/O errors on the folder itself (cannot list it, cannot
/// write or remove files in it).
/// Thread safety: not thread-safe; use one object per folder from one thread at a time.
class CheckpointStore {
 public:
  /// `keep` (>= 1, else std::invalid_argument) is how many valid generations save() leaves.
  /// Reads the test-only fault hook (see the top of this file); does no I/O.
  explicit CheckpointStore(std::filesystem::path dir, std::size_t keep = 2);

  /// Durably stores `payload` as generation G = 1 + the highest generation present in the folder
  /// (valid or not) or saved by this object since the last discard_all(), so generations only
  /// increase and never overwrite a file. Only after the new file is durable, deletes every
  /// checkpoint file except the newest `keep` valid ones (invalid files are deleted too).
  /// Returns G. Throws std::runtime_error on I/O errors (the previous checkpoints are intact).
  std::uint64_t save(const std::vector<std::uint8_t>& payload);

  /// Removes leftover temporaries, then verifies files from the newest generation down and
  /// returns the first valid one, with every rejected file before it.
  LoadResult load_latest();

  /// Removes every checkpoint file and temporary (for --fresh), then fsyncs the folder. The next
  /// save() is generation 1.
  void discard_all();

  const std::filesystem::path& dir() const { return dir_; }
  std::size_t keep() const { return keep_; }

 private:
  std::filesystem::path dir_;
  std::size_t keep_;
  std::uint64_t last_saved_ = 0;
  std::set<std::uint64_t> known_valid_;  // generations verified or written by this object
};

}  // namespace fdpe::runtime
