// A DDS domain id for a test, unique among the DDS test processes running on this host: the
// test takes an exclusive lock on /tmp/fdpe-dds-domain-<d>.lock, held until the process exits,
// starting the search at a PID-derived domain. Parallel ctest runs therefore never share a
// domain, so no test can match another test's endpoints.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <stdexcept>
#include <string>

int fdpe_test_domain() {
  constexpr int kFirst = 100, kCount = 120;  // domains 100..219 (ports stay below 65535)
  const int start = static_cast<int>(static_cast<unsigned>(getpid()) % kCount);
  for (int i = 0; i < kCount; ++i) {
    const int d = kFirst + (start + i) % kCount;
    const std::string path = "/tmp/fdpe-dds-domain-" + std::to_string(d) + ".lock";
    const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
    if (fd < 0) continue;
    if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return d;  // fd stays open: the lock lives with us
    ::close(fd);
  }
  throw std::runtime_error("no free DDS test domain in 100..219");
}
