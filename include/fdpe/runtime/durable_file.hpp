#pragma once
// Crash-safe whole-file writes: after write_file_durably() returns, the target holds exactly the
// new bytes even across a power loss or SIGKILL; before it returns (or if it throws), the target
// holds either its old content or, if it did not exist, nothing. Readers never see a partial file.
//
// Protocol: create "<path>.tmp.<pid>.<counter>" in the same folder (O_EXCL, mode 0640 & ~umask),
// write every byte (EINTR and short writes handled), fsync it, close it, rename() it over <path>,
// then fsync the folder so the rename itself is durable.
//
// Thread safety: the functions are reentrant; concurrent writes to *different* targets are safe.
// Concurrent writes to the same target are safe too (each uses its own temporary; the last
// rename wins), but the caller usually wants to avoid them.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace fdpe::runtime {

/// Writes `bytes` to `path` durably (see above). REQUIRES: the parent folder exists.
/// On any failure the temporary is removed and std::runtime_error is thrown with one line naming
/// the path and strerror(errno). If the failure is the final folder fsync, the rename has already
/// happened: the target may hold the new content, but its durability is not guaranteed.
void write_file_durably(const std::filesystem::path& path, const std::vector<std::uint8_t>& bytes);
void write_file_durably(const std::filesystem::path& path, const std::string& bytes);

/// Steps of write_file_durably() reported to an observer (used for fault injection in tests).
enum class DurableWriteStep {
  kHalfWritten,      ///< the first size/2 bytes are in the temporary file (not fsynced)
  kTemporarySynced,  ///< the temporary is complete, fsynced and closed; not yet renamed
  kRenamed,          ///< renamed over the target; the folder is not yet fsynced
};
using DurableWriteObserver = std::function<void(DurableWriteStep)>;

/// As above, with `observe` (may be empty) called at each step, in order, on the calling thread.
/// If the observer throws, the write is abandoned (temporary removed if not yet renamed) and the
/// exception propagates.
void write_file_durably(const std::filesystem::path& path, const std::uint8_t* data, std::size_t size,
                        const DurableWriteObserver& observe);

/// Reads the whole file. Throws std::runtime_error (one line: path and strerror) on failure.
std::vector<std::uint8_t> read_file(const std::filesystem::path& path);

/// fsyncs a folder, making renames and unlinks inside it durable. Throws std::runtime_error.
void fsync_directory(const std::filesystem::path& dir);

}  // namespace fdpe::runtime
