#include "fdpe/monitor/follower.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/inotify.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>

namespace fdpe::monitor {

namespace {

namespace fs = std::filesystem;
constexpr std::size_t kChunk = 1 << 16;

std::string errno_text(int e) { return std::strerror(e); }

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

/// Splits `data` into lines after `partial`; delivers each complete one.
std::size_t split(std::string& partial, const char* data, std::size_t n, std::size_t max_line,
                  const LogFollower::Sink& sink, const std::string& source) {
  std::size_t lines = 0;
  std::size_t from = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (data[i] != '\n') continue;
    if (partial.empty()) {
      sink(std::string_view(data + from, i - from), source);
    } else {
      partial.append(data + from, i - from);
      sink(partial, source);
      partial.clear();
    }
    ++lines;
    from = i + 1;
  }
  partial.append(data + from, n - from);
  if (partial.size() > max_line) {
    sink(partial, source);
    partial.clear();
    ++lines;
  }
  return lines;
}

}  // namespace

struct LogFollower::Impl {
  struct File {
    std::string path;
    int fd = -1;
    dev_t dev = 0;
    ino_t ino = 0;
    off_t offset = 0;
    std::string partial;
  };
  /// stdin, or a named pipe given on the command line: read(), never seek.
  struct Stream {
    std::string name;
    int fd = -1;
    bool owned = false;
    bool eof = false;
    std::string partial;
  };
  Options opts;
  std::vector<std::string> dirs;
  std::vector<File> files;
  std::set<std::string> known;  ///< paths in `files`
  std::vector<Stream> streams;
  int inotify = -1;
  int wake_fd = -1;

  ~Impl() {
    for (auto& f : files)
      if (f.fd >= 0) ::close(f.fd);
    for (auto& s : streams)
      if (s.owned && s.fd >= 0) ::close(s.fd);
    if (inotify >= 0) ::close(inotify);
    if (wake_fd >= 0) ::close(wake_fd);
  }

  void add_file(const std::string& path) {
    if (!known.insert(path).second) return;
    File f;
    f.path = path;
    files.push_back(std::move(f));
  }

  void watch(const std::string& dir) {
    if (inotify < 0) return;
    ::inotify_add_watch(inotify, dir.c_str(),
                        IN_CREATE | IN_MODIFY | IN_CLOSE_WRITE | IN_MOVED_TO | IN_MOVED_FROM | IN_DELETE | IN_ATTRIB);
  }

  void scan_dirs() {
    for (const auto& d : dirs) {
      DIR* dir = ::opendir(d.c_str());
      if (dir == nullptr) continue;
      std::vector<std::string> found;
      while (const dirent* e = ::readdir(dir)) {
        const std::string name = e->d_name;
        if (name.empty() || name[0] == '.' || !ends_with(name, ".log")) continue;
        const std::string path = (fs::path(d) / name).string();
        struct stat st {};
        if (::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode)) found.push_back(path);
      }
      ::closedir(dir);
      std::sort(found.begin(), found.end());
      for (const auto& p : found) add_file(p);
    }
  }

  /// Reads f.fd from f.offset to its end.
  std::size_t drain(File& f, const Sink& sink) {
    std::size_t lines = 0;
    std::string buf(kChunk, '\0');
    for (;;) {
      const ssize_t n = ::pread(f.fd, buf.data(), buf.size(), f.offset);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      f.offset += n;
      lines += split(f.partial, buf.data(), static_cast<std::size_t>(n), opts.max_line, sink, f.path);
    }
    return lines;
  }

  std::size_t flush_partial(std::string& partial, const Sink& sink, const std::string& source) {
    if (partial.empty()) return 0;
    sink(partial, source);
    partial.clear();
    return 1;
  }

  std::size_t read_file(File& f, const Sink& sink) {
    std::size_t lines = 0;
    struct stat st {};
    const bool exists = ::stat(f.path.c_str(), &st) == 0;
    if (f.fd >= 0 && (!exists || st.st_dev != f.dev || st.st_ino != f.ino)) {
      // Removed or replaced: what the old file still holds, then the new one from its start.
      lines += drain(f, sink);
      lines += flush_partial(f.partial, sink, f.path);
      ::close(f.fd);
      f.fd = -1;
    }
    if (!exists) return lines;
    if (f.fd < 0) {
      f.fd = ::open(f.path.c_str(), O_RDONLY | O_CLOEXEC);
      if (f.fd < 0) return lines;
      struct stat ost {};
      if (::fstat(f.fd, &ost) != 0) {
        ::close(f.fd);
        f.fd = -1;
        return lines;
      }
      f.dev = ost.st_dev;
      f.ino = ost.st_ino;
      f.offset = 0;
      f.partial.clear();
    } else if (st.st_size < f.offset) {
      f.offset = 0;  // truncated: its new content from the start
      f.partial.clear();
    }
    lines += drain(f, sink);
    if (!opts.follow) lines += flush_partial(f.partial, sink, f.path);
    return lines;
  }

  std::size_t read_stream(Stream& s, const Sink& sink) {
    std::size_t lines = 0;
    std::string buf(kChunk, '\0');
    while (!s.eof) {
      pollfd p{s.fd, POLLIN, 0};
      const int r = ::poll(&p, 1, opts.follow ? 0 : -1);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) break;  // nothing now (follow), or a poll error
      const ssize_t n = ::read(s.fd, buf.data(), buf.size());
      if (n < 0 && (errno == EINTR || errno == EAGAIN)) {
        if (opts.follow) break;
        continue;
      }
      if (n <= 0) {
        s.eof = true;
        break;
      }
      lines += split(s.partial, buf.data(), static_cast<std::size_t>(n), opts.max_line, sink, s.name);
    }
    if (s.eof || !opts.follow) lines += flush_partial(s.partial, sink, s.name);
    return lines;
  }
};

LogFollower::LogFollower(const std::vector<std::string>& paths) : LogFollower(paths, Options{}) {}

LogFollower::LogFollower(const std::vector<std::string>& paths, Options opts) : impl_(std::make_unique<Impl>()) {
  if (paths.empty()) throw std::invalid_argument("LogFollower: no paths");
  auto& m = *impl_;
  m.opts = opts;
  std::vector<std::string> parents;
  bool have_stdin = false;
  for (const auto& p : paths) {
    if (p == "-") {
      if (!have_stdin) m.streams.push_back({"-", STDIN_FILENO, false, false, {}});
      have_stdin = true;
      continue;
    }
    struct stat st {};
    if (::stat(p.c_str(), &st) != 0) throw PathError("cannot read " + p + ": " + errno_text(errno));
    const std::string abs = fs::absolute(p).lexically_normal().string();
    if (S_ISDIR(st.st_mode)) {
      DIR* d = ::opendir(p.c_str());
      if (d == nullptr) throw PathError("cannot read " + p + ": " + errno_text(errno));
      ::closedir(d);
      m.dirs.push_back(abs);
      struct stat lst {};
      const std::string logs = (fs::path(abs) / "logs").string();
      if (::stat(logs.c_str(), &lst) == 0 && S_ISDIR(lst.st_mode)) m.dirs.push_back(logs);
      continue;
    }
    const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC | (S_ISREG(st.st_mode) ? 0 : O_NONBLOCK));
    if (fd < 0) throw PathError("cannot read " + p + ": " + errno_text(errno));
    if (S_ISREG(st.st_mode)) {
      ::close(fd);
      m.add_file(abs);
      parents.push_back(fs::path(abs).parent_path().string());
    } else {
      m.streams.push_back({p, fd, true, false, {}});
    }
  }
  if (opts.follow) {
    m.inotify = ::inotify_init1(IN_NONBLOCK | IN_CLOEXEC);  // -1: poll on the timeout only
    for (const auto& d : m.dirs) m.watch(d);
    std::sort(parents.begin(), parents.end());
    parents.erase(std::unique(parents.begin(), parents.end()), parents.end());
    for (const auto& d : parents) m.watch(d);
    m.wake_fd = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  }
}

LogFollower::~LogFollower() = default;

std::size_t LogFollower::read(const Sink& sink) {
  auto& m = *impl_;
  if (m.inotify >= 0) {
    char buf[4096];
    while (::read(m.inotify, buf, sizeof buf) > 0) {
    }
  }
  m.scan_dirs();
  std::size_t lines = 0;
  for (auto& f : m.files) lines += m.read_file(f, sink);
  for (auto& s : m.streams) lines += m.read_stream(s, sink);
  return lines;
}

bool LogFollower::wait(double timeout_s) {
  auto& m = *impl_;
  std::vector<pollfd> fds;
  if (m.wake_fd >= 0) fds.push_back({m.wake_fd, POLLIN, 0});
  if (m.inotify >= 0) fds.push_back({m.inotify, POLLIN, 0});
  for (const auto& s : m.streams)
    if (!s.eof) fds.push_back({s.fd, POLLIN, 0});
  const int ms = timeout_s <= 0 ? 0 : static_cast<int>(std::min(std::ceil(timeout_s * 1000), 3.6e6));
  const int r = ::poll(fds.data(), fds.size(), ms);
  if (r > 0 && m.wake_fd >= 0 && (fds[0].revents & POLLIN)) {
    std::uint64_t v = 0;
    while (::read(m.wake_fd, &v, sizeof v) > 0) {
    }
    return false;
  }
  return true;
}

void LogFollower::wake() {
  if (impl_->wake_fd < 0) return;
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(impl_->wake_fd, &one, sizeof one);
}

bool LogFollower::exhausted() const {
  const auto& m = *impl_;
  if (!m.files.empty() || !m.dirs.empty()) return false;
  for (const auto& s : m.streams)
    if (!s.eof) return false;
  return true;
}

std::vector<std::string> LogFollower::files() const {
  std::vector<std::string> out;
  for (const auto& f : impl_->files) out.push_back(f.path);
  return out;
}

}  // namespace fdpe::monitor
