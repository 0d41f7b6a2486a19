#include "fdpe/runtime/durable_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace fdpe::runtime {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void throw_errno(const std::string& what, const fs::path& path, int err) {
  throw std::runtime_error(what + " " + path.string() + ": " + std::strerror(err));
}

// Returns 0 or an errno value.
int write_all(int fd, const std::uint8_t* data, std::size_t size) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      return errno;
    }
    data += n;
    size -= static_cast<std::size_t>(n);
  }
  return 0;
}

int fsync_retry(int fd) {
  while (::fsync(fd) != 0) {
    if (errno != EINTR) return errno;
  }
  return 0;
}

fs::path parent_or_dot(const fs::path& path) {
  return path.has_parent_path() ? path.parent_path() : fs::path(".");
}

// Removes the temporary unless it was renamed, and closes the descriptor, on every exit path.
class Temporary {
 public:
  Temporary(int fd, fs::path path) : fd_(fd), path_(std::move(path)) {}
  ~Temporary() {
    close();
    if (!path_.empty()) ::unlink(path_.c_str());
  }
  Temporary(const Temporary&) = delete;
  Temporary& operator=(const Temporary&) = delete;
  int fd() const { return fd_; }
  const fs::path& path() const { return path_; }
  int close() {
    if (fd_ < 0) return 0;
    // No retry on EINTR: on Linux the descriptor is released whatever close() returns.
    const int rc = ::close(fd_);
    fd_ = -1;
    return rc == 0 ? 0 : errno;
  }
  void renamed() { path_.clear(); }

 private:
  int fd_;
  fs::path path_;
};

}  // namespace

void write_file_durably(const fs::path& path, const std::uint8_t* data, std::size_t size,
                        const DurableWriteObserver& observe) {
  static std::atomic<unsigned long> counter{0};
  const std::string prefix = path.string() + ".tmp." + std::to_string(::getpid()) + ".";
  fs::path tmp_path;
  int fd = -1;
  // PIDs repeat across restarts (pid 1 in every container), so a temporary of a killed
  // predecessor may carry our name: never open an existing file, take the next counter value.
  for (int attempt = 0; fd < 0; ++attempt) {
    tmp_path = prefix + std::to_string(counter.fetch_add(1));
    fd = ::open(tmp_path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0640);
    if (fd < 0 && (errno != EEXIST || attempt >= 1000)) throw_errno("cannot create temporary", tmp_path, errno);
  }
  Temporary tmp(fd, tmp_path);
  const std::string via = " (temporary " + tmp_path.string() + ")";

  const std::size_t half = size / 2;
  if (const int err = write_all(tmp.fd(), data, half)) throw_errno("cannot write", path.string() + via, err);
  if (observe) observe(DurableWriteStep::kHalfWritten);
  if (const int err = write_all(tmp.fd(), data + half, size - half))
    throw_errno("cannot write", path.string() + via, err);
  if (const int err = fsync_retry(tmp.fd())) throw_errno("cannot fsync", path.string() + via, err);
  if (const int err = tmp.close()) throw_errno("cannot close", path.string() + via, err);
  if (observe) observe(DurableWriteStep::kTemporarySynced);

  if (::rename(tmp_path.c_str(), path.c_str()) != 0) throw_errno("cannot rename over", path.string() + via, errno);
  tmp.renamed();
  if (observe) observe(DurableWriteStep::kRenamed);
  fsync_directory(parent_or_dot(path));
}

void write_file_durably(const fs::path& path, const std::vector<std::uint8_t>& bytes) {
  write_file_durably(path, bytes.data(), bytes.size(), {});
}

void write_file_durably(const fs::path& path, const std::string& bytes) {
  write_file_durably(path, reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size(), {});
}

std::vector<std::uint8_t> read_file(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw_errno("cannot open", path, errno);
  std::vector<std::uint8_t> out;
  struct stat st {};
  if (::fstat(fd, &st) == 0 && st.st_size > 0) out.reserve(static_cast<std::size_t>(st.st_size));
  std::uint8_t buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      throw_errno("cannot read", path, err);
    }
    if (n == 0) break;
    out.insert(out.end(), buf, buf + n);
  }
  ::close(fd);
  return out;
}

void fsync_directory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw_errno("cannot open folder", dir, errno);
  const int err = fsync_retry(fd);
  ::close(fd);
  if (err != 0) throw_errno("cannot fsync folder", dir, err);
}

}  // namespace fdpe::runtime
