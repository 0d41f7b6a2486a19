#include "fdpe/runtime/allocator.hpp"

#include <malloc.h>
#include <sys/resource.h>

#include <fstream>
#include <string>

namespace fdpe::runtime {

bool keep_freed_memory() {
  const bool mmap_ok = mallopt(M_MMAP_THRESHOLD, static_cast<int>(kMmapThreshold)) == 1;
  const bool trim_ok = mallopt(M_TRIM_THRESHOLD, static_cast<int>(kTrimThreshold)) == 1;
  return mmap_ok && trim_ok;
}

void release_freed_memory() { (void)malloc_trim(0); }

namespace {
/// The value in KiB of `field` ("VmHWM:") in /proc/self/status, or -1.
std::int64_t status_kb(const char* field) {
  std::ifstream status("/proc/self/status");
  std::string key;
  while (status >> key) {
    if (key == field) {
      std::int64_t kb = -1;
      return status >> kb && kb >= 0 ? kb : -1;
    }
    status.ignore(1 << 20, '\n');
  }
  return -1;
}
}  // namespace

std::int64_t peak_resident_kb() {
  if (const std::int64_t kb = status_kb("VmHWM:"); kb >= 0) return kb;
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss;
}

std::int64_t resident_kb() { return status_kb("VmRSS:"); }

}  // namespace fdpe::runtime
