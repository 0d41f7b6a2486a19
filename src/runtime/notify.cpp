#include "fdpe/runtime/notify.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>

namespace fdpe::runtime::notify {

namespace {

std::string one_line(std::string s) {
  std::replace(s.begin(), s.end(), '\n', ' ');
  return s;
}

void send(const std::string& msg) {
  if (enabled()) sd_notify(0, msg.c_str());
}

void touch_health_file() {
  const char* path = std::getenv("FDPE_HEALTH_FILE");
  if (path == nullptr || *path == '\0') return;
  // utimensat refreshes an existing file; the first call creates it.
  if (utimensat(AT_FDCWD, path, nullptr, 0) == 0) return;
  const int fd = ::open(path, O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
  if (fd >= 0) ::close(fd);
}

}  // namespace

bool enabled() {
  const char* s = std::getenv("NOTIFY_SOCKET");
  return s != nullptr && *s != '\0';
}

void ready(const std::string& status) {
  touch_health_file();
  send(status.empty() ? "READY=1" : "READY=1\nSTATUS=" + one_line(status));
}

void status(const std::string& line) { send("STATUS=" + one_line(line)); }

void stopping(const std::string& status) {
  send(status.empty() ? "STOPPING=1" : "STOPPING=1\nSTATUS=" + one_line(status));
}

void alive() {
  send("WATCHDOG=1");
  touch_health_file();
}

double keepalive_interval_s() {
  std::uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) return static_cast<double>(usec) * 1e-6 / 2;
  const char* h = std::getenv("FDPE_HEALTH_FILE");
  if (h != nullptr && *h != '\0') return health_interval_s();
  return 0.0;
}

}  // namespace fdpe::runtime::notify
