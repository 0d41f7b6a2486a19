#pragma once
// A service manager's notification socket, for tests: an AF_UNIX datagram socket with
// SO_PASSCRED, as systemd binds it, and a thread that records every message with its sender's
// PID. Children started with NOTIFY_SOCKET=<path()> talk to it through libsystemd's sd_notify.
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace fdpe::test {

class NotifySocket {
 public:
  struct Message {
    pid_t pid;
    std::string text;  ///< e.g. "READY=1\nSTATUS=running"
    std::chrono::steady_clock::time_point at;  ///< when it arrived
  };

  explicit NotifySocket(std::filesystem::path path) : path_(std::move(path)) {
    std::filesystem::remove(path_);  // a stale socket file from an earlier run
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0) throw std::runtime_error("socket(AF_UNIX): " + std::string(std::strerror(errno)));
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    if (path_.string().size() >= sizeof a.sun_path) throw std::runtime_error("socket path too long: " + path_.string());
    std::strcpy(a.sun_path, path_.c_str());
    const int on = 1;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
        ::setsockopt(fd_, SOL_SOCKET, SO_PASSCRED, &on, sizeof on) != 0) {
      const std::string e = std::strerror(errno);
      ::close(fd_);
      throw std::runtime_error("cannot bind " + path_.string() + ": " + e);
    }
    thread_ = std::thread([this] { loop(); });
  }
  ~NotifySocket() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
    std::filesystem::remove(path_);
  }
  NotifySocket(const NotifySocket&) = delete;
  NotifySocket& operator=(const NotifySocket&) = delete;

  const std::filesystem::path& path() const { return path_; }
  /// The messages so far, in arrival order; only `pid`'s when pid > 0.
  std::vector<Message> messages(pid_t pid = 0) const {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<Message> out;
    for (const auto& m : got_)
      if (pid <= 0 || m.pid == pid) out.push_back(m);
    return out;
  }
  /// How many of `pid`'s messages contain the line `line` (e.g. "WATCHDOG=1").
  int count(pid_t pid, const std::string& line) const {
    int n = 0;
    for (const auto& m : messages(pid)) n += has_line(m.text, line) ? 1 : 0;
    return n;
  }
  static bool has_line(const std::string& text, const std::string& line) {
    return ("\n" + text + "\n").find("\n" + line + "\n") != std::string::npos;
  }

 private:
  void loop() {
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;  // 50 ms: how soon the destructor's stop is seen
      char buf[4096];
      alignas(cmsghdr) char ctl[CMSG_SPACE(sizeof(ucred))];
      iovec iov{buf, sizeof buf};
      msghdr mh{};
      mh.msg_iov = &iov;
      mh.msg_iovlen = 1;
      mh.msg_control = ctl;
      mh.msg_controllen = sizeof ctl;
      const ssize_t n = ::recvmsg(fd_, &mh, MSG_DONTWAIT);
      if (n < 0) continue;
      pid_t pid = -1;
      for (cmsghdr* c = CMSG_FIRSTHDR(&mh); c != nullptr; c = CMSG_NXTHDR(&mh, c))
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_CREDENTIALS) {
          ucred u{};
          std::memcpy(&u, CMSG_DATA(c), sizeof u);
          pid = u.pid;
        }
      std::lock_guard<std::mutex> lk(mu_);
      got_.push_back({pid, std::string(buf, static_cast<std::size_t>(n)), std::chrono::steady_clock::now()});
    }
  }

  std::filesystem::path path_;
  int fd_ = -1;
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  std::vector<Message> got_;
  std::thread thread_;
};

}  // namespace fdpe::test
