#include "fdpe/runtime/allocator.hpp"

#include <malloc.h>

namespace fdpe::runtime {

bool keep_freed_memory() {
  const bool mmap_ok = mallopt(M_MMAP_THRESHOLD, static_cast<int>(kMmapThreshold)) == 1;
  const bool trim_ok = mallopt(M_TRIM_THRESHOLD, static_cast<int>(kTrimThreshold)) == 1;
  return mmap_ok && trim_ok;
}

}  // namespace fdpe::runtime
