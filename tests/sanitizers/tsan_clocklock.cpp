// pthread_mutex_clocklock for ThreadSanitizer builds only (FDPE_SANITIZE=thread; docs/sanitizers.md).
//
// std::timed_mutex::try_lock_until(steady_clock) and std::recursive_timed_mutex compile to
// pthread_mutex_clocklock (glibc 2.30+). gcc 12's libtsan has no interceptor for it (`nm -D
// libtsan.so.2` lists pthread_mutex_timedlock, pthread_cond_clockwait, but not
// pthread_mutex_clocklock), and Fast DDS 2.9.1 takes its writer, reader and participant mutexes
// that way (libfastrtps.so.2.9 imports pthread_mutex_clocklock@GLIBC_2.34). TSan then sees every
// unlock of those mutexes but not the lock: it reports "unlock of an unlocked mutex", and, worse,
// misses the happens-before edge the lock makes, so data handed from one thread to another under
// such a mutex shows as a race.
//
// This library, linked into every executable of a TSan build (before libc in the lookup order),
// defines pthread_mutex_clocklock as pthread_mutex_timedlock on the equivalent CLOCK_REALTIME
// deadline. pthread_mutex_timedlock is intercepted, so TSan sees the acquisition. The deadline
// moves with the real-time clock, unlike a steady one: a difference that matters only if the
// clock is set during a test, and only for how long a timed lock waits.
#include <cerrno>
#include <ctime>

#include <pthread.h>

extern "C" int pthread_mutex_clocklock(pthread_mutex_t* mutex, clockid_t clock, const struct timespec* abstime) noexcept {
  if (clock == CLOCK_REALTIME) {
    return pthread_mutex_timedlock(mutex, abstime);
  }
  if (clock != CLOCK_MONOTONIC) {
    return EINVAL;  // as glibc: only these two clocks
  }
  if (abstime == nullptr || abstime->tv_nsec < 0 || abstime->tv_nsec >= 1000000000L) {
    return EINVAL;
  }
  struct timespec now_mono {};
  struct timespec now_real {};
  clock_gettime(CLOCK_MONOTONIC, &now_mono);
  clock_gettime(CLOCK_REALTIME, &now_real);
  // real deadline = now_real + (abstime - now_mono), normalised; a past deadline stays past.
  long long sec = static_cast<long long>(now_real.tv_sec) + (abstime->tv_sec - now_mono.tv_sec);
  long nsec = now_real.tv_nsec + (abstime->tv_nsec - now_mono.tv_nsec);
  while (nsec < 0) {
    nsec += 1000000000L;
    --sec;
  }
  while (nsec >= 1000000000L) {
    nsec -= 1000000000L;
    ++sec;
  }
  if (sec < 0) {
    sec = 0;
    nsec = 0;
  }
  struct timespec deadline {};
  deadline.tv_sec = static_cast<time_t>(sec);
  deadline.tv_nsec = nsec;
  return pthread_mutex_timedlock(mutex, &deadline);
}
