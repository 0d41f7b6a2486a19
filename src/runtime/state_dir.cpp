#include "fdpe/runtime/state_dir.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>
#include <system_error>

namespace fdpe::runtime {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void throw_errno(const std::string& what, const fs::path& path, int err) {
  throw std::runtime_error(what + " " + path.string() + ": " + std::strerror(err));
}

// The holder's PID as written in the lock file, or "unknown" (not written yet, or unreadable).
std::string read_holder_pid(int fd) {
  char buf[32] = {};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  if (n <= 0) return "unknown";
  std::string s(buf, static_cast<std::size_t>(n));
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos) return "unknown";
  return s;
}

}  // namespace

StateDirLock::StateDirLock(fs::path dir) : dir_(std::move(dir)) {
  std::error_code ec;
  if (fs::create_directories(dir_, ec)) {
    fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec,
                    fs::perm_options::replace, ec);
  }
  if (ec) throw std::runtime_error("cannot create state directory " + dir_.string() + ": " + ec.message());

  const fs::path lock_path = dir_ / "lock";
  fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0640);
  if (fd_ < 0) throw_errno("cannot open lock file", lock_path, errno);

  int rc;
  do {
    rc = ::flock(fd_, LOCK_EX | LOCK_NB);
  } while (rc != 0 && errno == EINTR);
  if (rc != 0) {
    const int err = errno;
    const std::string holder = err == EWOULDBLOCK ? read_holder_pid(fd_) : std::string();
    ::close(fd_);
    fd_ = -1;
    if (err == EWOULDBLOCK)
      throw std::runtime_error("state directory " + dir_.string() + " is in use by another process (pid " + holder +
                               ")");
    throw_errno("cannot lock", lock_path, err);
  }

  const std::string pid = std::to_string(::getpid()) + "\n";
  errno = 0;
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
    const int err = errno != 0 ? errno : EIO;
    ::close(fd_);
    fd_ = -1;
    throw_errno("cannot write PID to lock file", lock_path, err);
  }
}

StateDirLock::~StateDirLock() {
  if (fd_ < 0) return;
  // Clear the PID while still holding the lock, so that a PID in an unlocked file is never current.
  [[maybe_unused]] const int rc = ::ftruncate(fd_, 0);  // best effort; the lock goes anyway
  ::close(fd_);
}

}  // namespace fdpe::runtime
