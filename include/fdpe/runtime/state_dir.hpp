#pragma once
// Exclusive ownership of an agent's state directory, so that two processes (a restarted agent
// and a stale one, or two agents configured with the same folder) never write the same
// checkpoints.
#include <filesystem>

namespace fdpe::runtime {

/// Creates `dir` if missing (create_directories; a folder created here gets mode 0750), then
/// takes an exclusive, non-blocking flock(2) on "<dir>/lock" (created with mode 0640 if missing)
/// and writes the holder's PID into it ("<pid>\n").
///
/// Throws std::runtime_error("state directory <dir> is in use by another process (pid <N>)") if
/// another open of the lock file holds it (another process, or another StateDirLock in this
/// process); <N> is read from the lock file ("unknown" if the holder has not written it yet).
/// Throws std::runtime_error (path and strerror) if the folder or the lock file cannot be made.
///
/// The lock is released when the object is destroyed or the process dies, however it dies (flock
/// semantics: the kernel drops it with the last descriptor of the open file). The descriptor is
/// close-on-exec, so exec'd children do not inherit it; a fork()ed child that does not exec shares
/// it and keeps the lock alive until it exits too. The lock file is never deleted (deleting it
/// would race with the next holder); its PID is cleared on destruction, so a PID in an unlocked
/// file is stale. flock is not reliable on NFS: keep state directories on local filesystems.
///
/// Thread safety: construction and destruction are not synchronised; use one object per folder.
class StateDirLock {
 public:
  explicit StateDirLock(std::filesystem::path dir);
  ~StateDirLock();
  StateDirLock(const StateDirLock&) = delete;
  StateDirLock& operator=(const StateDirLock&) = delete;

  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  int fd_ = -1;
};

}  // namespace fdpe::runtime
