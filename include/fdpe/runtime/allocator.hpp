#pragma once
// How the services' heap returns memory to the kernel.
//
// glibc serves an allocation above its mmap threshold (128 KiB at first, raised dynamically)
// with a fresh mmap, and gives freed memory at the top of a heap back with munmap or
// madvise(MADV_DONTNEED). The next allocation of that size then faults every page in again. An
// agent allocates and frees the same few large buffers at every checkpoint (the retention
// window's copy and its CBOR encoding: about 1 MB at K=2 with a checkpoint every 100 epochs,
// 5 MB at degree 10), so each checkpoint cost hundreds to thousands of page faults and TLB
// shootdowns that interrupt the agent's own threads. On the virtual machines of docs/benchmarks.md
// that made an encode 35-85 x slower than its copies (bench_checkpoint), and the lockstep round
// beside it 3-6 x slower for the few epochs a checkpoint lasted.
#include <cstddef>
#include <cstdint>

namespace fdpe::runtime {

/// The thresholds keep_freed_memory() sets: allocations up to kMmapThreshold come from the heap,
/// and a heap keeps up to kTrimThreshold of free memory at its top for reuse.
inline constexpr std::size_t kMmapThreshold = std::size_t{32} << 20;
inline constexpr std::size_t kTrimThreshold = std::size_t{64} << 20;

/// Sets glibc's M_MMAP_THRESHOLD and M_TRIM_THRESHOLD (which also stops their dynamic
/// adjustment), so that buffers freed and allocated again are reused without page faults. The
/// peak resident size is unchanged; memory freed below the peak stays resident. Returns false
/// if glibc refused a value. Call it once, first thing in main() (runtime::run_service does).
/// Thread safety: safe at any time (mallopt locks), but meant for start-up.
bool keep_freed_memory();

/// Gives the free memory of every heap back to the kernel (malloc_trim): once, after a large
/// transient such as the dataset's load, whose buffers keep_freed_memory() would otherwise keep
/// resident (some of them in a Fast DDS thread's arena, which the agent's thread never reuses).
void release_freed_memory();

/// The process's own peak resident set in KiB: VmHWM of /proc/self/status (getrusage's
/// ru_maxrss where that is unreadable). Not ru_maxrss first: Linux carries the peak of the image
/// a process replaced at exec over into it, so for a process that fdpe-swarm, systemd or a shell
/// forked and exec'd, ru_maxrss is at least its launcher's resident size at the fork (fdpe-swarm
/// held 84 MiB when it started the agents, against an agent's own 52 MiB at N = 60 000).
std::int64_t peak_resident_kb();
/// The process's resident set now in KiB (VmRSS), or -1 where /proc is unreadable.
std::int64_t resident_kb();

}  // namespace fdpe::runtime
