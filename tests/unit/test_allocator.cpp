// runtime::keep_freed_memory(): a large buffer comes from the heap, not from a mapping of its
// own, and once freed it stays in the heap for the next one. Checked with mallinfo2(), in a
// process of its own (the thresholds are process-wide), not timed.
#include <gtest/gtest.h>
#include <malloc.h>

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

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

// Started again by RuntimePeakResident below with FDPE_PEAK_RESIDENT_CHILD set: reports its
// peak_resident_kb() and ru_maxrss on stdout and exits before any test runs.
const bool kReportsAsChild = [] {
  if (std::getenv("FDPE_PEAK_RESIDENT_CHILD") == nullptr) return false;
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  std::printf("%lld %ld\n", static_cast<long long>(fdpe::runtime::peak_resident_kb()), ru.ru_maxrss);
  std::fflush(stdout);
  _exit(0);
}();

TEST(RuntimePeakResident, IsTheProcesssOwnNotItsLaunchersAtTheFork) {
  // This process holds 160 MiB, then forks and execs itself: the child's own peak is a test
  // binary's few MB, whatever the kernel carries over into ru_maxrss (at least 160 MiB on Linux).
  constexpr std::size_t kHeld = std::size_t{160} << 20;
  char* held = static_cast<char*>(std::malloc(kHeld));
  ASSERT_NE(held, nullptr);
  std::memset(held, 1, kHeld);
  EXPECT_GE(fdpe::runtime::peak_resident_kb(), static_cast<std::int64_t>(kHeld >> 10));
  EXPECT_GE(fdpe::runtime::resident_kb(), static_cast<std::int64_t>(kHeld >> 10));
  EXPECT_LE(fdpe::runtime::resident_kb(), fdpe::runtime::peak_resident_kb());
  int out[2];
  ASSERT_EQ(pipe(out), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    dup2(out[1], STDOUT_FILENO);
    char env[] = "FDPE_PEAK_RESIDENT_CHILD=1";
    char* const envp[] = {env, nullptr};
    execle("/proc/self/exe", "test_allocator", static_cast<char*>(nullptr), envp);
    _exit(127);
  }
  close(out[1]);
  char buf[128] = {};
  const ssize_t n = read(out[0], buf, sizeof buf - 1);
  close(out[0]);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  ASSERT_GT(n, 0);
  long long own = 0;
  long carried = 0;
  ASSERT_EQ(std::sscanf(buf, "%lld %ld", &own, &carried), 2) << buf;
  EXPECT_GT(own, 0);
  EXPECT_LT(own, static_cast<long long>(kHeld >> 11)) << "the child's peak includes its launcher's (ru_maxrss " << carried << " kB)";
  std::printf("child: peak_resident_kb %lld kB, ru_maxrss %ld kB\n", own, carried);
  std::free(held);
}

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
