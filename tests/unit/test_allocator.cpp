// runtime::keep_freed_memory(): a large buffer comes from the heap, not from a mapping of its
// own, and once freed it stays in the heap for the next one. Checked with mallinfo2(), in a
// process of its own (the thresholds are process-wide), not timed.
#include <gtest/gtest.h>
#include <malloc.h>

#include <cstdlib>
#include <cstring>

#include "fdpe/runtime/allocator.hpp"

// A sanitizer's allocator replaces glibc's: there is nothing of glibc's to observe.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define FDPE_SANITIZER_ALLOCATOR 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define FDPE_SANITIZER_ALLOCATOR 1
#endif
#endif

namespace {

TEST(RuntimeAllocator, LargeBuffersComeFromTheHeapAndStayThereWhenFreed) {
#ifdef FDPE_SANITIZER_ALLOCATOR
  GTEST_SKIP() << "a sanitizer's allocator replaces glibc's (mallopt and mallinfo2 do not apply)";
#else
  constexpr std::size_t kMiB = std::size_t{1} << 20;
  // glibc's default, which the services change: a fresh 8 MiB buffer is a mapping of its own.
  {
    const std::size_t mapped_before = mallinfo2().hblkhd;
    void* p = std::malloc(8 * kMiB);
    ASSERT_NE(p, nullptr);
    ASSERT_GE(mallinfo2().hblkhd, mapped_before + 8 * kMiB) << "glibc's default no longer maps large buffers";
    std::free(p);
  }
  ASSERT_TRUE(fdpe::runtime::keep_freed_memory());
  // Larger than anything freed before (glibc's dynamic threshold would map it, and trim it when
  // freed: its trim threshold follows at twice the 8 MiB).
  const std::size_t mapped_before = mallinfo2().hblkhd;
  void* p = std::malloc(24 * kMiB);
  ASSERT_NE(p, nullptr);
  std::memset(p, 1, 24 * kMiB);
  EXPECT_EQ(mallinfo2().hblkhd, mapped_before) << "a 24 MiB buffer was mapped";
  std::free(p);
  const struct mallinfo2 kept = mallinfo2();
  EXPECT_GE(kept.fordblks, 24 * kMiB) << "the freed buffer was given back to the kernel";
  void* q = std::malloc(24 * kMiB);  // reuses it: the heap does not grow
  ASSERT_NE(q, nullptr);
  EXPECT_EQ(mallinfo2().arena, kept.arena);
  std::free(q);
#endif
}

}  // namespace
