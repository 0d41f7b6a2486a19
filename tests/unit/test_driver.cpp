// Unit tests of the per-agent driver and what surrounds it: the stop token, the round schedule,
// the receive-side round buffer, AgentRunner (against a small non-blocking two-agent exchange of
// this file, with injected pending/failure statuses), the simulator as K runners, the agent
// checkpoint payload and the agent results file. Suites are named Driver* so that
// `ctest -R Driver` finds them all.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/agent/journal.hpp"
#include "fdpe/agent/observers.hpp"
#include "fdpe/agent/state.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/exchange.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/net/protocol.hpp"
#include "fdpe/net/round_buffer.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"
#include "../support/exchange_state.hpp"

using namespace fdpe;
namespace fs = std::filesystem;
using core::ExchangeStatus;
using core::IterationTag;
using core::RunnerOutcome;
using core::RunnerPhase;

namespace {

const std::string kConfigDir = FDPE_CONFIG_DIR;

std::uint64_t bits(double d) {
  std::uint64_t u = 0;
  std::memcpy(&u, &d, sizeof u);
  return u;
}

/// Bit-for-bit equality of two vectors of doubles (so -0.0 != 0.0 and NaN == the same NaN).
::testing::AssertionResult same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size())
    return ::testing::AssertionFailure() << "sizes " << a.size() << " and " << b.size();
  for (std::size_t i = 0; i < a.size(); ++i)
    if (bits(a[i]) != bits(b[i]))
      return ::testing::AssertionFailure() << "entry " << i << ": " << report::double_hex(a[i]) << " vs "
                                           << report::double_hex(b[i]);
  return ::testing::AssertionSuccess();
}

std::vector<double> to_vector(const Eigen::Ref<const Eigen::VectorXd>& v) {
  return std::vector<double>(v.data(), v.data() + v.size());
}

/// A one-shot gate made of a mutex and a condition variable.
class Latch {
 public:
  void open() {
    {
      std::lock_guard<std::mutex> lk(mu_);
      open_ = true;
    }
    cv_.notify_all();
  }
  void wait() {
    std::unique_lock<std::mutex> lk(mu_);
    cv_.wait(lk, [&] { return open_; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = false;
};

// =============================================================================================
// StopSource / StopToken / StopCallback
// =============================================================================================

TEST(DriverStopToken, CallbacksRunOnceOnRequestStop) {
  core::StopSource src;
  const core::StopToken tok = src.token();
  EXPECT_TRUE(tok.stop_possible());
  EXPECT_FALSE(tok.stop_requested());
  EXPECT_FALSE(src.stop_requested());
  int a = 0, b = 0;
  core::StopCallback ca(tok, [&] { ++a; });
  core::StopCallback cb(tok, [&] { ++b; });
  EXPECT_EQ(a, 0);  // registration alone runs nothing
  EXPECT_EQ(b, 0);
  src.request_stop();
  EXPECT_EQ(a, 1);
  EXPECT_EQ(b, 1);
  EXPECT_TRUE(tok.stop_requested());
  EXPECT_TRUE(src.stop_requested());
  src.request_stop();  // later calls do nothing
  core::StopSource copy = src;
  copy.request_stop();
  EXPECT_EQ(a, 1);
  EXPECT_EQ(b, 1);
}

TEST(DriverStopToken, CopiesOfASourceShareTheState) {
  core::StopSource src;
  const core::StopSource copy = src;  // NOLINT(performance-unnecessary-copy-initialization)
  const core::StopToken tok = src.token();
  int n = 0;
  core::StopCallback cb(copy.token(), [&] { ++n; });
  copy.request_stop();
  EXPECT_TRUE(src.stop_requested());
  EXPECT_TRUE(tok.stop_requested());
  EXPECT_EQ(n, 1);
  // A separate source is independent.
  core::StopSource other;
  EXPECT_FALSE(other.stop_requested());
}

TEST(DriverStopToken, CallbackRunsOnTheThreadThatRequestsTheStop) {
  core::StopSource src;
  std::thread::id ran_on;
  core::StopCallback cb(src.token(), [&] { ran_on = std::this_thread::get_id(); });
  std::thread::id stopper_id;
  std::thread stopper([&] {
    stopper_id = std::this_thread::get_id();
    src.request_stop();
  });
  stopper.join();
  EXPECT_EQ(ran_on, stopper_id);
  EXPECT_NE(ran_on, std::this_thread::get_id());
}

TEST(DriverStopToken, CallbackRegisteredAfterTheStopRunsAtOnceInTheConstructor) {
  core::StopSource src;
  src.request_stop();
  int n = 0;
  std::thread::id ran_on;
  {
    core::StopCallback cb(src.token(), [&] {
      ++n;
      ran_on = std::this_thread::get_id();
    });
    EXPECT_EQ(n, 1);  // before the constructor returned
    EXPECT_EQ(ran_on, std::this_thread::get_id());
  }
  src.request_stop();
  EXPECT_EQ(n, 1);
}

TEST(DriverStopToken, DestroyedCallbackNeverRuns) {
  core::StopSource src;
  int destroyed = 0, kept = 0;
  {
    core::StopCallback cb(src.token(), [&] { ++destroyed; });
  }
  core::StopCallback keep(src.token(), [&] { ++kept; });
  src.request_stop();
  EXPECT_EQ(destroyed, 0);
  EXPECT_EQ(kept, 1);
}

TEST(DriverStopToken, CallbackMayDestroyAnotherCallbackThatThenNeverRuns) {
  // Whichever of the two runs first destroys the other one (order is unspecified): exactly one
  // runs, and nothing deadlocks although the destructor runs on the stopping thread.
  core::StopSource src;
  std::unique_ptr<core::StopCallback> a, b;
  int ran_a = 0, ran_b = 0;
  a = std::make_unique<core::StopCallback>(src.token(), [&] {
    ++ran_a;
    b.reset();
  });
  b = std::make_unique<core::StopCallback>(src.token(), [&] {
    ++ran_b;
    a.reset();
  });
  src.request_stop();
  EXPECT_EQ(ran_a + ran_b, 1);
  a.reset();
  b.reset();
}

TEST(DriverStopToken, CallbackMayRequestTheStopAgainAndRegisterAnotherCallback) {
  core::StopSource src;
  int inner = 0, outer = 0;
  std::unique_ptr<core::StopCallback> late;
  core::StopCallback cb(src.token(), [&] {
    ++outer;
    src.request_stop();  // re-entrant: does nothing, must not deadlock
    late = std::make_unique<core::StopCallback>(src.token(), [&] { ++inner; });  // stopped: runs at once
  });
  src.request_stop();
  EXPECT_EQ(outer, 1);
  EXPECT_EQ(inner, 1);
}

TEST(DriverStopToken, DestructorWaitsForACallbackRunningOnAnotherThread) {
  core::StopSource src;
  Latch entered, release, destroying;
  std::atomic<bool> fn_returned{false};
  auto cb = std::make_unique<core::StopCallback>(src.token(), [&] {
    entered.open();
    release.wait();
    fn_returned.store(true);
  });
  std::thread stopper([&] { src.request_stop(); });
  entered.wait();  // the callback is now running on `stopper`
  bool returned_before_destructor_finished = false;
  std::atomic<bool> destroyer_done{false};
  std::thread destroyer([&] {
    destroying.open();
    cb.reset();  // must block until the callback has returned
    returned_before_destructor_finished = fn_returned.load();
    destroyer_done.store(true);
  });
  destroying.wait();
  // Not needed for a correct destructor (it blocks until the callback returns, whenever the
  // callback is released); it only gives a destructor that does not wait the chance to return
  // first, so that the test catches one reliably. No timing is asserted.
  for (int i = 0; i < 20000 && !destroyer_done.load(); ++i) std::this_thread::yield();
  release.open();
  destroyer.join();
  stopper.join();
  EXPECT_TRUE(returned_before_destructor_finished);
  EXPECT_TRUE(fn_returned.load());
}

TEST(DriverStopToken, EveryCallbackRegisteredConcurrentlyWithTheStopRunsExactlyOnce) {
  core::StopSource src;
  constexpr int kThreads = 4, kPerThread = 500;
  std::vector<std::atomic<int>> runs(kThreads * kPerThread);
  for (auto& r : runs) r.store(0);
  std::vector<std::vector<std::unique_ptr<core::StopCallback>>> cbs(kThreads);
  Latch go;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      go.wait();
      for (int i = 0; i < kPerThread; ++i) {
        std::atomic<int>* slot = &runs[static_cast<std::size_t>(t * kPerThread + i)];
        cbs[static_cast<std::size_t>(t)].push_back(std::make_unique<core::StopCallback>(src.token(), [slot] { ++*slot; }));
      }
    });
  }
  go.open();
  src.request_stop();
  for (auto& th : threads) th.join();
  for (std::size_t i = 0; i < runs.size(); ++i) ASSERT_EQ(runs[i].load(), 1) << "callback " << i;
  cbs.clear();
}

TEST(DriverStopToken, DefaultTokenNeverStops) {
  const core::StopToken tok;
  EXPECT_FALSE(tok.stop_possible());
  EXPECT_FALSE(tok.stop_requested());
  int n = 0;
  {
    core::StopCallback cb(tok, [&] { ++n; });
  }
  EXPECT_EQ(n, 0);
  // An unrelated source stopping does not reach it.
  core::StopSource src;
  src.request_stop();
  EXPECT_FALSE(tok.stop_requested());
  EXPECT_EQ(n, 0);
}

// =============================================================================================
// RoundSchedule / IterationTag
// =============================================================================================

TEST(DriverRoundSchedule, IndexAndTagRoundTripOverEveryRound) {
  const core::RoundSchedule s{3, 4, 5};
  EXPECT_EQ(s.rounds(), 60);
  EXPECT_EQ(s.rounds_per_run(), 20);
  std::int64_t expected = 0;
  IterationTag prev{0, -1, 0};
  for (std::uint32_t r = 0; r < s.runs; ++r) {
    for (std::int64_t e = 0; e < s.epochs; ++e) {
      for (std::int32_t i = 0; i < s.iterations; ++i, ++expected) {
        const IterationTag t{r, e, i};
        SCOPED_TRACE(t.str());
        ASSERT_TRUE(s.contains(t));
        ASSERT_EQ(s.index(t), expected);  // tag order is round order
        ASSERT_EQ(s.tag(expected), t);
        ASSERT_TRUE(prev < t);
        ASSERT_FALSE(t < prev);
        ASSERT_FALSE(t < t);
        prev = t;
      }
    }
  }
  EXPECT_EQ(expected, s.rounds());
}

TEST(DriverRoundSchedule, OnePastTheEndTag) {
  const core::RoundSchedule s{3, 4, 5};
  const IterationTag end = s.tag(s.rounds());
  EXPECT_EQ(end, (IterationTag{3, 0, 0}));
  EXPECT_FALSE(s.contains(end));
  EXPECT_TRUE(s.tag(s.rounds() - 1) < end);
  const core::RoundSchedule one{1, 1, 1};
  EXPECT_EQ(one.tag(0), (IterationTag{0, 0, 0}));
  EXPECT_EQ(one.tag(1), (IterationTag{1, 0, 0}));
}

TEST(DriverRoundSchedule, Contains) {
  const core::RoundSchedule s{2, 3, 4};
  EXPECT_TRUE(s.contains({0, 0, 0}));
  EXPECT_TRUE(s.contains({1, 2, 3}));
  EXPECT_FALSE(s.contains({2, 0, 0}));
  EXPECT_FALSE(s.contains({0, 3, 0}));
  EXPECT_FALSE(s.contains({0, -1, 0}));
  EXPECT_FALSE(s.contains({0, 0, 4}));
  EXPECT_FALSE(s.contains({0, 0, -1}));
}

TEST(DriverRoundSchedule, TagOrderAndText) {
  EXPECT_TRUE((IterationTag{0, 9, 9}) < (IterationTag{1, 0, 0}));
  EXPECT_TRUE((IterationTag{1, 0, 9}) < (IterationTag{1, 1, 0}));
  EXPECT_TRUE((IterationTag{1, 1, 0}) < (IterationTag{1, 1, 1}));
  EXPECT_NE((IterationTag{1, 1, 0}), (IterationTag{1, 1, 1}));
  EXPECT_EQ((IterationTag{2, 7, 3}).str(), "run 2 epoch 7 iteration 3");
}

// =============================================================================================
// RoundBuffer
// =============================================================================================

using net::Admission;
using net::RoundBuffer;

std::vector<double> vec(double a, double b) { return {a, b}; }

Admission offer(RoundBuffer& rb, int sender, std::int64_t round, const std::vector<double>& v) {
  return rb.offer(sender, round, v.data(), v.size());
}

TEST(DriverRoundBuffer, ConstructorValidates) {
  EXPECT_THROW(RoundBuffer({1, 3}, 0, 2), core::InvalidArgument);
  EXPECT_THROW(RoundBuffer({1, 3}, 2, -1), core::InvalidArgument);
  EXPECT_THROW(RoundBuffer({1, 3}, 2, 2, 0), core::InvalidArgument);
  EXPECT_THROW(RoundBuffer({3, 1}, 2, 2), core::InvalidArgument);
  EXPECT_THROW(RoundBuffer({1, 1}, 2, 2), core::InvalidArgument);
  EXPECT_NO_THROW(RoundBuffer({}, 1, 0));
}

TEST(DriverRoundBuffer, AdmissionsOfOneRound) {
  RoundBuffer rb({1, 3}, 2, 2);
  EXPECT_EQ(rb.floor(), 0);
  EXPECT_EQ(offer(rb, 1, 0, vec(1.0, 2.0)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 1, 0, vec(1.0, 2.0)), Admission::kDuplicate);
  EXPECT_EQ(offer(rb, 1, 0, vec(1.0, 2.5)), Admission::kReplayMismatch);
  EXPECT_EQ(offer(rb, 1, 0, vec(1.0, 2.0)), Admission::kDuplicate);  // the first one is kept
  // Bits, not values: -0.0 is another vector than 0.0, and the same NaN is a duplicate.
  EXPECT_EQ(offer(rb, 3, 0, vec(0.0, std::nan(""))), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 3, 0, vec(-0.0, std::nan(""))), Admission::kReplayMismatch);
  EXPECT_EQ(offer(rb, 3, 0, vec(0.0, std::nan(""))), Admission::kDuplicate);
  EXPECT_EQ(offer(rb, 2, 0, vec(1.0, 2.0)), Admission::kUnknownSender);
  EXPECT_EQ(offer(rb, 4, 0, vec(1.0, 2.0)), Admission::kUnknownSender);
  const std::vector<double> three{1.0, 2.0, 3.0}, one{1.0};
  EXPECT_EQ(offer(rb, 1, 1, three), Admission::kWrongLength);
  EXPECT_EQ(offer(rb, 1, 1, one), Admission::kWrongLength);
  EXPECT_EQ(offer(rb, 1, -1, vec(1.0, 2.0)), Admission::kStale);
  EXPECT_EQ(rb.find(1, 1), nullptr);  // the wrong-length vector was not kept
  ASSERT_NE(rb.find(1, 0), nullptr);
  EXPECT_TRUE(same_bits(*rb.find(1, 0), vec(1.0, 2.0)));
  EXPECT_STREQ(net::to_string(Admission::kAccepted), "accepted");
  EXPECT_STREQ(net::to_string(Admission::kReplayMismatch), "replay_mismatch");
}

TEST(DriverRoundBuffer, WindowAndOpen) {
  RoundBuffer rb({1, 3}, 2, 2);
  EXPECT_EQ(rb.window_end(1), 1);
  EXPECT_EQ(offer(rb, 1, 1, vec(1, 1)), Admission::kAccepted);  // floor + 1: a neighbour one ahead
  EXPECT_EQ(offer(rb, 1, 2, vec(2, 2)), Admission::kOutsideWindow);
  EXPECT_EQ(rb.find(1, 2), nullptr);
  rb.open(1, 5);
  EXPECT_EQ(rb.window_end(1), 5);
  EXPECT_EQ(rb.window_end(3), 1);  // per sender
  EXPECT_EQ(offer(rb, 1, 2, vec(2, 2)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 1, 5, vec(5, 5)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 1, 6, vec(6, 6)), Admission::kOutsideWindow);
  EXPECT_EQ(offer(rb, 3, 2, vec(2, 2)), Admission::kOutsideWindow);
  rb.open(1, 3);  // never narrows
  EXPECT_EQ(rb.window_end(1), 5);
  rb.open(7, 100);  // not a sender: ignored
  EXPECT_EQ(rb.window_end(1), 5);
  // A wider `ahead`.
  RoundBuffer wide({1}, 2, 0, 3);
  EXPECT_EQ(wide.window_end(1), 3);
  EXPECT_EQ(offer(wide, 1, 3, vec(3, 3)), Admission::kAccepted);
  EXPECT_EQ(offer(wide, 1, 4, vec(4, 4)), Admission::kOutsideWindow);
  wide.seek(1);
  EXPECT_EQ(wide.window_end(1), 4);
  EXPECT_EQ(offer(wide, 1, 4, vec(4, 4)), Admission::kAccepted);
}

TEST(DriverRoundBuffer, SeekCompleteMissingAndTakeInSenderOrder) {
  RoundBuffer rb({1, 3, 8}, 2, 1);
  EXPECT_FALSE(rb.complete());
  EXPECT_EQ(rb.missing(), (std::vector<int>{1, 3, 8}));
  EXPECT_THROW(rb.take(), core::InvalidArgument);
  EXPECT_EQ(offer(rb, 8, 0, vec(8, 0)), Admission::kAccepted);  // arrival order differs from sender order
  EXPECT_EQ(offer(rb, 3, 0, vec(3, 0)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 3, 1, vec(3, 1)), Admission::kAccepted);  // early, for the next round
  EXPECT_EQ(rb.missing(), (std::vector<int>{1}));
  EXPECT_FALSE(rb.complete());
  EXPECT_EQ(offer(rb, 1, 0, vec(1, 0)), Admission::kAccepted);
  EXPECT_TRUE(rb.complete());
  EXPECT_TRUE(rb.missing().empty());
  const std::vector<const double*>& out = rb.take();
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out[0][0], 1.0);
  EXPECT_EQ(out[1][0], 3.0);
  EXPECT_EQ(out[2][0], 8.0);
  for (const double* p : out) EXPECT_EQ(p[1], 0.0);
  // The next round: the early vector is there already.
  EXPECT_FALSE(rb.seek(1));
  EXPECT_EQ(rb.floor(), 1);
  EXPECT_EQ(rb.missing(), (std::vector<int>{1, 8}));
  EXPECT_EQ(offer(rb, 1, 1, vec(1, 1)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 8, 1, vec(8, 1)), Admission::kAccepted);
  EXPECT_TRUE(rb.complete());
  const auto& out1 = rb.take();
  EXPECT_EQ(out1[0][1], 1.0);
  EXPECT_EQ(out1[1][0], 3.0);
  EXPECT_EQ(out1[2][0], 8.0);
  // seek returns completeness at once, and refuses to go back.
  EXPECT_EQ(offer(rb, 1, 2, vec(1, 2)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 3, 2, vec(3, 2)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 8, 2, vec(8, 2)), Admission::kAccepted);
  EXPECT_TRUE(rb.seek(2));
  EXPECT_THROW(rb.seek(1), core::InvalidArgument);
}

TEST(DriverRoundBuffer, SeekOverSeveralRoundsRetainsWhatArrived) {
  RoundBuffer rb({1}, 2, 3);
  EXPECT_EQ(offer(rb, 1, 0, vec(0, 0)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 1, 1, vec(1, 1)), Admission::kAccepted);
  EXPECT_FALSE(rb.seek(3));  // rounds 0..2 become retained; 2 never arrived
  ASSERT_NE(rb.find(1, 0), nullptr);
  ASSERT_NE(rb.find(1, 1), nullptr);
  EXPECT_EQ(rb.find(1, 2), nullptr);
  EXPECT_EQ(offer(rb, 1, 1, vec(1, 1)), Admission::kDuplicate);
  EXPECT_EQ(offer(rb, 1, 0, vec(9, 9)), Admission::kReplayMismatch);
  EXPECT_EQ(offer(rb, 1, 2, vec(2, 2)), Admission::kStale);  // collected without it: unverifiable
  EXPECT_EQ(rb.find(1, 2), nullptr);
}

TEST(DriverRoundBuffer, RetentionKeepsExactlyRetentionRounds) {
  for (std::int64_t R : {0, 1, 3, 7}) {
    SCOPED_TRACE("retention " + std::to_string(R));
    RoundBuffer rb({1, 3}, 2, R);
    constexpr std::int64_t kRounds = 20;
    for (std::int64_t r = 0; r < kRounds; ++r) {
      if (r > 0) rb.seek(r);
      for (int s : {1, 3}) ASSERT_EQ(offer(rb, s, r, vec(s, static_cast<double>(r))), Admission::kAccepted);
      ASSERT_TRUE(rb.complete());
      rb.take();
    }
    rb.seek(kRounds);
    for (int s : {1, 3}) {
      int kept = 0;
      for (std::int64_t r = 0; r < kRounds; ++r) {
        const auto* v = rb.find(s, r);
        if (r >= kRounds - R) {
          ASSERT_NE(v, nullptr) << "round " << r;
          EXPECT_TRUE(same_bits(*v, vec(s, static_cast<double>(r))));
          ++kept;
          EXPECT_EQ(offer(rb, s, r, vec(s, static_cast<double>(r))), Admission::kDuplicate) << r;
          EXPECT_EQ(offer(rb, s, r, vec(s, r + 0.5)), Admission::kReplayMismatch) << r;
        } else {
          EXPECT_EQ(v, nullptr) << "round " << r;
          EXPECT_EQ(offer(rb, s, r, vec(s, static_cast<double>(r))), Admission::kStale) << r;
        }
      }
      EXPECT_EQ(kept, R);
    }
  }
}

TEST(DriverRoundBuffer, ResetRetainsNothingAndRoundsBelowItAreStale) {
  RoundBuffer rb({1, 3}, 2, 4);
  for (std::int64_t r = 0; r < 6; ++r) {
    if (r > 0) rb.seek(r);
    for (int s : {1, 3}) offer(rb, s, r, vec(s, static_cast<double>(r)));
  }
  rb.open(1, 50);
  rb.reset(10);
  EXPECT_EQ(rb.floor(), 10);
  EXPECT_EQ(rb.window_end(1), 11);  // reset drops the open() limit too
  for (std::int64_t r = 0; r < 10; ++r) {
    EXPECT_EQ(rb.find(1, r), nullptr) << r;
    EXPECT_EQ(offer(rb, 1, r, vec(1, static_cast<double>(r))), Admission::kStale) << r;  // never retained after reset
  }
  EXPECT_EQ(offer(rb, 1, 10, vec(1, 10)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 1, 12, vec(1, 12)), Admission::kOutsideWindow);
}

TEST(DriverRoundBuffer, RetainAndFind) {
  RoundBuffer rb({1, 3}, 2, 3);
  rb.reset(10);
  rb.retain(1, 9, vec(1, 9));
  rb.retain(1, 7, vec(1, 7));  // below the first kept slot: fills downwards
  ASSERT_NE(rb.find(1, 9), nullptr);
  ASSERT_NE(rb.find(1, 7), nullptr);
  EXPECT_EQ(rb.find(1, 8), nullptr);
  EXPECT_EQ(rb.find(3, 9), nullptr);
  EXPECT_EQ(rb.find(2, 9), nullptr);
  EXPECT_TRUE(same_bits(*rb.find(1, 9), vec(1, 9)));
  EXPECT_TRUE(same_bits(*rb.find(1, 7), vec(1, 7)));
  EXPECT_EQ(offer(rb, 1, 9, vec(1, 9)), Admission::kDuplicate);
  EXPECT_EQ(offer(rb, 1, 9, vec(1, 9.5)), Admission::kReplayMismatch);
  EXPECT_EQ(offer(rb, 1, 8, vec(1, 8)), Admission::kStale);
  // The current round still works normally around the retained ones.
  EXPECT_EQ(offer(rb, 1, 10, vec(1, 10)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 3, 10, vec(3, 10)), Admission::kAccepted);
  EXPECT_TRUE(rb.complete());
  EXPECT_EQ(rb.take()[0][1], 10.0);
  // REQUIRES round < floor, within the retention, a sender, the right length.
  EXPECT_THROW(rb.retain(1, 10, vec(1, 10)), core::InvalidArgument);
  EXPECT_THROW(rb.retain(1, 6, vec(1, 6)), core::InvalidArgument);
  EXPECT_THROW(rb.retain(2, 9, vec(2, 9)), core::InvalidArgument);
  EXPECT_THROW(rb.retain(3, 9, {1.0}), core::InvalidArgument);
  // Retained vectors age out like collected ones.
  rb.seek(12);
  EXPECT_NE(rb.find(1, 9), nullptr);
  EXPECT_EQ(rb.find(1, 7), nullptr);
  EXPECT_EQ(offer(rb, 1, 7, vec(1, 7)), Admission::kStale);
}

TEST(DriverRoundBuffer, FloodOfFarFutureRoundsIsRefusedAndTheRoundStillCompletes) {
  RoundBuffer rb({1, 3}, 2, 2);
  rb.reset(5);
  const std::vector<double> junk = vec(42.0, 42.0);
  for (std::int64_t i = 0; i < 100000; ++i)
    ASSERT_EQ(rb.offer(1, 7 + i, junk.data(), junk.size()), Admission::kOutsideWindow) << i;
  for (std::int64_t i = 0; i < 100000; i += 997) ASSERT_EQ(rb.find(1, 7 + i), nullptr);
  EXPECT_EQ(rb.window_end(1), 6);
  EXPECT_EQ(rb.floor(), 5);
  // The same flood after an open() is bounded by the open limit.
  rb.open(1, 9);
  int accepted = 0;
  for (std::int64_t i = 0; i < 100000; ++i) {
    const Admission a = rb.offer(1, 7 + i, junk.data(), junk.size());
    if (a == Admission::kAccepted) {
      ++accepted;
    } else {
      ASSERT_EQ(a, Admission::kOutsideWindow) << i;
    }
  }
  EXPECT_EQ(accepted, 3);  // rounds 7, 8, 9
  // Real vectors still complete the round, and the take() gives them.
  EXPECT_FALSE(rb.complete());
  EXPECT_EQ(rb.missing(), (std::vector<int>{1, 3}));
  EXPECT_EQ(offer(rb, 1, 5, vec(1, 5)), Admission::kAccepted);
  EXPECT_EQ(offer(rb, 3, 5, vec(3, 5)), Admission::kAccepted);
  ASSERT_TRUE(rb.complete());
  const auto& out = rb.take();
  EXPECT_EQ(out[0][0], 1.0);
  EXPECT_EQ(out[1][0], 3.0);
  EXPECT_EQ(out[0][1], 5.0);
}

// =============================================================================================
// AgentRunner against a small non-blocking exchange of this file
// =============================================================================================

/// A perfect network for the agents of `graph`, with copies of every vector, tag checks, start
/// and end barriers, and injected statuses. Never blocks: a call that cannot complete yet
/// returns kPending. One thread steps every agent.
class TestNetwork {
 public:
  struct Injection {
    int pending_starts = 0;    ///< the next this many start() calls return kPending
    int pending_collects = 0;  ///< likewise collect()
    int pending_finishes = 0;  ///< likewise finish()
    std::optional<ExchangeStatus> start_status;   ///< start() returns this
    std::optional<ExchangeStatus> finish_status;  ///< finish() returns this
    std::optional<IterationTag> fail_collect_at;  ///< collect() of this tag returns collect_status
    ExchangeStatus collect_status = ExchangeStatus::kOk;
  };
  struct Counts {
    int starts = 0, publishes = 0, collects = 0, finishes = 0, abandons = 0;
    int non_finite_published = 0;  ///< vectors with a NaN or infinite entry that were published
    int order_errors = 0;          ///< publish/collect of an unexpected tag
    std::optional<IterationTag> started_at;
  };

  TestNetwork(const core::Graph& graph, core::RoundSchedule schedule) : schedule_(schedule) {
    const auto K = static_cast<std::size_t>(graph.num_agents);
    for (std::size_t k = 0; k < K; ++k) endpoints_.push_back(std::make_unique<Endpoint>(*this, graph.neighbours[k]));
  }
  core::NeighbourExchange& endpoint(int k) { return *endpoints_[static_cast<std::size_t>(k)]; }
  Injection& inject(int k) { return endpoints_[static_cast<std::size_t>(k)]->inject; }
  const Counts& counts(int k) const { return endpoints_[static_cast<std::size_t>(k)]->counts; }

 private:
  class Endpoint final : public core::NeighbourExchange {
   public:
    Endpoint(TestNetwork& net, std::vector<int> nbrs) : net_(net), nbrs_(std::move(nbrs)) {}
    const std::vector<int>& neighbours() const override { return nbrs_; }

    ExchangeStatus start(const IterationTag& resume) override {
      ++counts.starts;
      if (counts.started_at && *counts.started_at != resume) ++counts.order_errors;  // same resume every call
      counts.started_at = resume;
      next_ = resume;
      if (inject.start_status) return *inject.start_status;
      if (inject.pending_starts > 0) {
        --inject.pending_starts;
        return ExchangeStatus::kPending;
      }
      for (int n : nbrs_) {
        const Endpoint& o = net_.peer(n);
        if (!o.counts.started_at) return ExchangeStatus::kPending;
        if (*o.counts.started_at != resume) ++counts.order_errors;  // a perfect swarm resumes together
      }
      return ExchangeStatus::kOk;
    }
    void publish(const IterationTag& tag, const std::vector<double>& phi) override {
      ++counts.publishes;
      if (tag != next_ || !net_.schedule_.contains(tag)) ++counts.order_errors;
      for (double v : phi)
        if (!std::isfinite(v)) {
          ++counts.non_finite_published;
          break;
        }
      sent_[tag] = phi;
      last_published_ = tag;
      next_ = net_.schedule_.tag(net_.schedule_.index(tag) + 1);
    }
    ExchangeStatus collect(const IterationTag& tag, const std::vector<const double*>*& out) override {
      ++counts.collects;
      if (!last_published_ || *last_published_ != tag) ++counts.order_errors;
      if (inject.fail_collect_at && *inject.fail_collect_at == tag) return inject.collect_status;
      if (inject.pending_collects > 0) {
        --inject.pending_collects;
        return ExchangeStatus::kPending;
      }
      list_.clear();
      for (int n : nbrs_) {
        const Endpoint& o = net_.peer(n);
        const auto it = o.sent_.find(tag);
        if (it == o.sent_.end()) return o.abandoned_ ? ExchangeStatus::kPeerLost : ExchangeStatus::kPending;
        list_.push_back(it->second.data());
      }
      out = &list_;
      return ExchangeStatus::kOk;
    }
    ExchangeStatus finish() override {
      ++counts.finishes;
      finishing_ = true;
      if (inject.finish_status) return *inject.finish_status;
      if (inject.pending_finishes > 0) {
        --inject.pending_finishes;
        return ExchangeStatus::kPending;
      }
      for (int n : nbrs_)
        if (!net_.peer(n).finishing_) return ExchangeStatus::kPending;
      return ExchangeStatus::kOk;
    }
    void abandon() override {
      ++counts.abandons;
      abandoned_ = true;
    }

    Injection inject;
    Counts counts;

   private:
    TestNetwork& net_;
    std::vector<int> nbrs_;
    std::map<IterationTag, std::vector<double>> sent_;
    std::vector<const double*> list_;
    IterationTag next_;
    std::optional<IterationTag> last_published_;
    bool finishing_ = false;
    bool abandoned_ = false;
  };
  const Endpoint& peer(int n) const { return *endpoints_[static_cast<std::size_t>(n)]; }

  core::RoundSchedule schedule_;
  std::vector<std::unique_ptr<Endpoint>> endpoints_;
};

/// A blocking exchange for one agent with one neighbour that echoes the agent's own vector back
/// (so run() can be used on one thread). Counts calls.
class EchoExchange final : public core::NeighbourExchange {
 public:
  explicit EchoExchange(int neighbour) : nbrs_{neighbour} {}
  const std::vector<int>& neighbours() const override { return nbrs_; }
  ExchangeStatus start(const IterationTag&) override {
    ++starts;
    return ExchangeStatus::kOk;
  }
  void publish(const IterationTag&, const std::vector<double>& phi) override {
    ++publishes;
    if (on_publish) on_publish();
    own_ = phi;
  }
  ExchangeStatus collect(const IterationTag&, const std::vector<const double*>*& out) override {
    ++collects;
    list_.assign(1, own_.data());
    out = &list_;
    return ExchangeStatus::kOk;
  }
  ExchangeStatus finish() override {
    ++finishes;
    return ExchangeStatus::kOk;
  }
  int starts = 0, publishes = 0, collects = 0, finishes = 0;
  std::function<void()> on_publish;

 private:
  std::vector<int> nbrs_;
  std::vector<double> own_;
  std::vector<const double*> list_;
};

/// config/small.yaml reduced to two agents joined by one edge and a few epochs.
config::Config two_agent_config(std::int64_t epochs) {
  config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.swarm.agents = 2;
  cfg.topology.kind = "explicit";
  cfg.topology.edges = {{0, 1}};
  cfg.algorithm.epochs = epochs;
  return cfg;
}

/// Everything a test needs to build the runners of a session.
struct Session {
  config::Config cfg;
  problem::Scenario sc;
  std::vector<config::RunConfig> runs;
  core::RoundSchedule schedule;
  Session(config::Config c, std::vector<config::RunConfig> r)
      : cfg(std::move(c)), sc(problem::build_scenario(cfg)), runs(std::move(r)) {
    schedule = core::RoundSchedule{static_cast<std::uint32_t>(runs.size()), cfg.algorithm.epochs, sc.J()};
  }
  int K() const { return sc.K(); }
  core::AgentRunner::Factory factory(int k) const {
    return problem::algorithm_factory(cfg, runs, k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, sc.net);
  }
  std::vector<std::unique_ptr<core::AgentRunner>> runners(TestNetwork& net, core::AgentRunner::Options o = {}) const {
    std::vector<std::unique_ptr<core::AgentRunner>> rs;
    for (int k = 0; k < K(); ++k)
      rs.push_back(std::make_unique<core::AgentRunner>(k, schedule, factory(k), net.endpoint(k), o));
    return rs;
  }
};

/// Steps every runner that is not done, one step each in agent order, until all are done or
/// `until` (checked after every single step) holds. Returns false when it gave up.
bool drive(const std::vector<std::unique_ptr<core::AgentRunner>>& rs, const std::function<bool()>& until = {}) {
  for (long guard = 0; guard < 10'000'000; ++guard) {
    bool all_done = true;
    for (const auto& r : rs) {
      if (r->phase() == RunnerPhase::kDone) continue;
      all_done = false;
      r->step();
      if (until && until()) return true;
    }
    if (all_done) return true;
  }
  return false;
}

/// Records what a runner's observers see.
class Recorder : public core::RunnerObserver {
 public:
  explicit Recorder(core::AgentRunner::Factory f = {}) : factory_(std::move(f)) {}
  void on_start(const core::AgentRunner& r) override {
    events.push_back("start");
    EXPECT_NE(r.phase(), RunnerPhase::kReceive);
  }
  void on_run_start(const core::AgentRunner& r) override {
    events.push_back("run_start " + std::to_string(r.run_index()) + (r.resumed() ? " resumed" : ""));
    EXPECT_NE(r.algorithm(), nullptr);
    if (!r.resumed()) {
      EXPECT_EQ(r.algorithm()->epoch(), 0);
    }
  }
  void on_epoch_end(const core::AgentRunner& r) override {
    events.push_back("epoch_end " + std::to_string(r.run_index()) + " " + std::to_string(r.algorithm()->epoch()));
    EXPECT_EQ(r.tag().epoch, r.algorithm()->epoch());
    EXPECT_EQ(r.tag().iteration, 0);
    EXPECT_EQ(r.algorithm()->iteration(), 0);
  }
  void on_checkpoint_due(const core::AgentRunner& r) override {
    core::RunnerPosition p = r.position();
    std::string e = "checkpoint run=" + std::to_string(p.run);
    if (p.algorithm.empty()) {
      e += " empty";
    } else if (factory_) {
      auto alg = factory_(p.run, p.agreed);
      alg->restore_state(p.algorithm);
      e += " epoch=" + std::to_string(alg->epoch()) + " iteration=" + std::to_string(alg->iteration());
    }
    events.push_back(e);
    checkpoints.push_back(std::move(p));
    if (on_checkpoint) on_checkpoint(r);
  }
  void on_run_end(const core::AgentRunner& r) override {
    events.push_back("run_end " + std::to_string(r.run_index()) + (r.divergence() ? " diverged" : ""));
    final_theta[r.run_index()] = to_vector(r.algorithm()->theta());
    if (!r.divergence()) {
      EXPECT_EQ(r.algorithm()->epoch(), r.schedule().epochs);
    }
  }
  void on_finish(const core::AgentRunner& r) override {
    events.push_back("finish");
    EXPECT_EQ(r.phase(), RunnerPhase::kDone);
  }

  std::vector<std::string> events;
  std::vector<core::RunnerPosition> checkpoints;
  std::map<std::uint32_t, std::vector<double>> final_theta;  ///< per run, at its end
  std::function<void(const core::AgentRunner&)> on_checkpoint;

 private:
  core::AgentRunner::Factory factory_;
};

config::RunConfig run_named(const config::Config& c, const std::string& name) {
  for (const auto& r : c.algorithm.runs)
    if (r.name == name) return r;
  throw std::runtime_error("no run " + name);
}

TEST(DriverRunner, StepsThroughRunsAndEpochsWithObserversInOrder) {
  const config::Config cfg = two_agent_config(5);
  const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
  ASSERT_EQ(s.schedule.iterations, 30);
  TestNetwork net(s.sc.net.graph, s.schedule);
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 2;
  auto rs = s.runners(net, opt);
  std::vector<std::unique_ptr<Recorder>> recs;
  for (int k = 0; k < 2; ++k) {
    recs.push_back(std::make_unique<Recorder>(s.factory(k)));
    rs[static_cast<std::size_t>(k)]->add_observer(*recs.back());
  }
  Recorder second;  // observers are called in the order added; a second one sees the same
  rs[0]->add_observer(second);
  for (const auto& r : rs) {
    EXPECT_EQ(r->phase(), RunnerPhase::kStarting);
    EXPECT_EQ(r->outcome(), RunnerOutcome::kRunning);
    EXPECT_EQ(r->algorithm(), nullptr);
    EXPECT_EQ(r->rounds_done(), 0);
    EXPECT_EQ(r->tag(), (IterationTag{0, 0, 0}));
  }
  ASSERT_TRUE(drive(rs));

  std::vector<std::string> expected = {"start"};
  for (std::uint32_t run = 0; run < 2; ++run) {
    const std::string r = std::to_string(run);
    expected.push_back("run_start " + r);
    for (int e = 1; e <= 5; ++e) {
      expected.push_back("epoch_end " + r + " " + std::to_string(e));
      if (e == 2 || e == 4) expected.push_back("checkpoint run=" + r + " epoch=" + std::to_string(e) + " iteration=0");
    }
    expected.push_back("run_end " + r);
    expected.push_back("checkpoint run=" + std::to_string(run + 1) + " empty");
  }
  expected.push_back("finish");
  for (int k = 0; k < 2; ++k) {
    SCOPED_TRACE("agent " + std::to_string(k));
    const auto& r = *rs[static_cast<std::size_t>(k)];
    EXPECT_EQ(recs[static_cast<std::size_t>(k)]->events, expected);
    EXPECT_EQ(r.outcome(), RunnerOutcome::kCompleted);
    EXPECT_EQ(r.phase(), RunnerPhase::kDone);
    EXPECT_EQ(r.exchange_status(), ExchangeStatus::kOk);
    EXPECT_FALSE(r.divergence().has_value());
    EXPECT_EQ(r.tag(), s.schedule.tag(s.schedule.rounds()));  // one past the end
    EXPECT_EQ(r.rounds_done(), s.schedule.rounds());
    ASSERT_NE(r.algorithm(), nullptr);  // the last run's stays readable
    EXPECT_EQ(r.algorithm()->kind(), core::AlgorithmKind::kGtd2);
    EXPECT_EQ(r.algorithm()->epoch(), 5);
    EXPECT_EQ(r.position().run, 2u);
    EXPECT_TRUE(r.position().algorithm.empty());
    const auto& c = net.counts(k);
    EXPECT_EQ(c.publishes, s.schedule.rounds());
    EXPECT_EQ(c.order_errors, 0);
    EXPECT_EQ(c.abandons, 0);
    EXPECT_EQ(c.started_at, (IterationTag{0, 0, 0}));
    // Stepping a finished runner does nothing more.
    const int finishes = c.finishes;
    EXPECT_EQ(rs[static_cast<std::size_t>(k)]->step(), RunnerOutcome::kCompleted);
    EXPECT_EQ(net.counts(k).finishes, finishes);
  }
  EXPECT_EQ(second.events.size(), expected.size());
  // The run-end checkpoint position says "next run, not started".
  const auto& cps = recs[0]->checkpoints;
  ASSERT_EQ(cps.size(), 6u);
  EXPECT_EQ(cps[2].run, 1u);
  EXPECT_TRUE(cps[2].algorithm.empty());
  EXPECT_EQ(cps[5].run, 2u);
  EXPECT_TRUE(cps[5].algorithm.empty());
  EXPECT_EQ(cps[0].run, 0u);
  EXPECT_FALSE(cps[0].algorithm.empty());
}

TEST(DriverRunner, CheckpointsOnlyAtRunEndsWhenTheIntervalIsZero) {
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "alg2"), run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net);  // default options: checkpoint_every_epochs = 0
  Recorder rec(s.factory(0));
  rs[0]->add_observer(rec);
  ASSERT_TRUE(drive(rs));
  std::vector<std::string> cps;
  for (const auto& e : rec.events)
    if (e.rfind("checkpoint", 0) == 0) cps.push_back(e);
  EXPECT_EQ(cps, (std::vector<std::string>{"checkpoint run=1 empty", "checkpoint run=2 empty", "checkpoint run=3 empty"}));
  // Also: the interval 1 gives every epoch except the last one of each run, plus the run end.
  TestNetwork net1(s.sc.net.graph, s.schedule);
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  auto rs1 = s.runners(net1, opt);
  Recorder rec1(s.factory(0));
  rs1[0]->add_observer(rec1);
  ASSERT_TRUE(drive(rs1));
  EXPECT_EQ(rec1.checkpoints.size(), 3u * 3u);
}

TEST(DriverRunner, ConstructorRejectsAnEmptyScheduleAndANegativeInterval) {
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  EXPECT_THROW(core::AgentRunner(0, core::RoundSchedule{0, 2, 30}, s.factory(0), net.endpoint(0)), core::InvalidArgument);
  EXPECT_THROW(core::AgentRunner(0, core::RoundSchedule{1, 0, 30}, s.factory(0), net.endpoint(0)), core::InvalidArgument);
  EXPECT_THROW(core::AgentRunner(0, core::RoundSchedule{1, 2, 0}, s.factory(0), net.endpoint(0)), core::InvalidArgument);
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = -1;
  EXPECT_THROW(core::AgentRunner(0, s.schedule, s.factory(0), net.endpoint(0), opt), core::InvalidArgument);
  EXPECT_THROW(core::AgentRunner(0, s.schedule, core::AgentRunner::Factory{}, net.endpoint(0)), core::InvalidArgument);
  // A factory whose algorithm has another J than the schedule is refused when the run is built.
  core::AgentRunner wrong(0, core::RoundSchedule{1, 2, 29}, s.factory(0), net.endpoint(0));
  net.inject(0).start_status = ExchangeStatus::kOk;
  EXPECT_THROW(wrong.step(), core::InvalidArgument);
}

/// The final thetas of every agent for every run of an uninterrupted session.
std::vector<std::map<std::uint32_t, std::vector<double>>> reference_thetas(const Session& s,
                                                                           core::AgentRunner::Options opt = {}) {
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net, opt);
  std::vector<std::unique_ptr<Recorder>> recs;
  for (auto& r : rs) {
    recs.push_back(std::make_unique<Recorder>());
    r->add_observer(*recs.back());
  }
  EXPECT_TRUE(drive(rs));
  std::vector<std::map<std::uint32_t, std::vector<double>>> out;
  for (const auto& rec : recs) out.push_back(rec->final_theta);
  return out;
}

TEST(DriverRunner, PendingLeavesThePhaseUnchanged) {
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "fast_diffusion")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  net.inject(0).pending_starts = 2;
  net.inject(1).pending_finishes = 3;
  auto rs = s.runners(net);
  Recorder rec0, rec1;
  rs[0]->add_observer(rec0);
  rs[1]->add_observer(rec1);
  core::AgentRunner& a = *rs[0];
  core::AgentRunner& b = *rs[1];

  // Start barrier: an injected pending, then b arrives, then a's second injected pending.
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_TRUE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kStarting);
  EXPECT_TRUE(rec0.events.empty());
  EXPECT_EQ(b.step(), RunnerOutcome::kRunning);  // a has arrived: b passes
  EXPECT_FALSE(b.pending());
  EXPECT_EQ(b.phase(), RunnerPhase::kSend);
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_TRUE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kStarting);
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_FALSE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kSend);
  EXPECT_EQ(rec0.events, (std::vector<std::string>{"start", "run_start 0"}));

  // A collect before the neighbour published: pending, same phase and tag, nothing combined.
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);  // send
  EXPECT_EQ(a.phase(), RunnerPhase::kReceive);
  const std::vector<double> psi_before = a.algorithm()->psi();
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_TRUE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kReceive);
  EXPECT_EQ(a.tag(), (IterationTag{0, 0, 0}));
  EXPECT_TRUE(same_bits(a.algorithm()->psi(), psi_before));
  EXPECT_EQ(a.rounds_done(), 0);
  // An injected pending although the vector is there.
  EXPECT_EQ(b.step(), RunnerOutcome::kRunning);  // b sends
  net.inject(0).pending_collects = 1;
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_TRUE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kReceive);
  EXPECT_EQ(a.step(), RunnerOutcome::kRunning);
  EXPECT_FALSE(a.pending());
  EXPECT_EQ(a.phase(), RunnerPhase::kSend);
  EXPECT_EQ(a.tag(), (IterationTag{0, 0, 1}));
  EXPECT_EQ(a.rounds_done(), 1);

  // Run to the end barrier; b's finish is pending three times.
  ASSERT_TRUE(drive(rs, [&] { return b.phase() == RunnerPhase::kFinishing && b.pending(); }));
  for (int i = 0; i < 5 && b.phase() != RunnerPhase::kDone; ++i) {
    EXPECT_EQ(b.phase(), RunnerPhase::kFinishing);
    EXPECT_EQ(b.outcome(), RunnerOutcome::kRunning);
    EXPECT_EQ(std::count(rec1.events.begin(), rec1.events.end(), "finish"), 0);
    b.step();
  }
  ASSERT_TRUE(drive(rs));
  EXPECT_EQ(a.outcome(), RunnerOutcome::kCompleted);
  EXPECT_EQ(b.outcome(), RunnerOutcome::kCompleted);
  EXPECT_FALSE(b.pending());
  EXPECT_EQ(net.counts(1).finishes, 4);  // three pending, then ok
  EXPECT_EQ(net.counts(0).order_errors + net.counts(1).order_errors, 0);
  // Deferring changes nothing in the bits.
  const auto ref = reference_thetas(s);
  EXPECT_TRUE(same_bits(rec0.final_theta.at(0), ref[0].at(0)));
  EXPECT_TRUE(same_bits(rec1.final_theta.at(0), ref[1].at(0)));
}

RunnerOutcome expected_outcome(ExchangeStatus s) {
  switch (s) {
    case ExchangeStatus::kTimeout: return RunnerOutcome::kTimeout;
    case ExchangeStatus::kPeerLost: return RunnerOutcome::kPeerLost;
    case ExchangeStatus::kFailed: return RunnerOutcome::kFailed;
    case ExchangeStatus::kStopped: return RunnerOutcome::kStopped;
    default: return RunnerOutcome::kRunning;
  }
}

TEST(DriverRunner, ExchangeFailuresMapToOutcomes) {
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "gtd2"), run_named(cfg, "alg2")});
  enum class Where { kStart, kCollect, kFinish };
  for (const ExchangeStatus st :
       {ExchangeStatus::kTimeout, ExchangeStatus::kPeerLost, ExchangeStatus::kFailed, ExchangeStatus::kStopped}) {
    for (const Where where : {Where::kStart, Where::kCollect, Where::kFinish}) {
      SCOPED_TRACE(std::string(core::to_string(st)) + " at " +
                   (where == Where::kStart ? "start" : where == Where::kCollect ? "collect" : "finish"));
      TestNetwork net(s.sc.net.graph, s.schedule);
      const IterationTag at{1, 1, 17};
      if (where == Where::kStart) net.inject(0).start_status = st;
      if (where == Where::kCollect) {
        net.inject(0).fail_collect_at = at;
        net.inject(0).collect_status = st;
      }
      if (where == Where::kFinish) net.inject(0).finish_status = st;
      auto rs = s.runners(net);
      Recorder rec;
      rs[0]->add_observer(rec);
      ASSERT_TRUE(drive(rs, [&] { return rs[0]->phase() == RunnerPhase::kDone; }));
      const core::AgentRunner& r = *rs[0];
      EXPECT_EQ(r.outcome(), expected_outcome(st));
      EXPECT_EQ(r.exchange_status(), st);
      EXPECT_EQ(r.phase(), RunnerPhase::kDone);
      EXPECT_FALSE(r.pending());
      EXPECT_FALSE(r.divergence().has_value());
      EXPECT_EQ(net.counts(0).abandons, 0);  // the exchange announced its own failure
      EXPECT_EQ(std::count(rec.events.begin(), rec.events.end(), "finish"), 0);
      if (where == Where::kStart) {
        EXPECT_TRUE(rec.events.empty());
        EXPECT_EQ(r.algorithm(), nullptr);
        EXPECT_EQ(r.rounds_done(), 0);
      }
      if (where == Where::kCollect) {
        EXPECT_EQ(r.tag(), at);
        EXPECT_EQ(r.rounds_done(), s.schedule.index(at));
      }
      if (where == Where::kFinish) {
        EXPECT_EQ(r.rounds_done(), s.schedule.rounds());
      }
      // The outcome sticks; nothing more is asked of the exchange.
      const auto before = net.counts(0);
      EXPECT_EQ(rs[0]->step(), expected_outcome(st));
      EXPECT_EQ(net.counts(0).starts, before.starts);
      EXPECT_EQ(net.counts(0).publishes, before.publishes);
      EXPECT_EQ(net.counts(0).collects, before.collects);
      EXPECT_EQ(net.counts(0).finishes, before.finishes);
      EXPECT_EQ(rs[0]->outcome(), expected_outcome(st));
    }
  }
  EXPECT_STREQ(core::to_string(RunnerOutcome::kPeerLost), "peer_lost");
  EXPECT_STREQ(core::to_string(ExchangeStatus::kTimeout), "timeout");
}

TEST(DriverRunner, RunDrivesABlockingExchangeToCompletion) {
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "alg2")});
  EchoExchange ex(1);
  core::AgentRunner r(0, s.schedule, s.factory(0), ex);
  Recorder rec;
  r.add_observer(rec);
  EXPECT_EQ(r.run(), RunnerOutcome::kCompleted);
  EXPECT_EQ(r.rounds_done(), s.schedule.rounds());
  EXPECT_EQ(ex.publishes, s.schedule.rounds());
  EXPECT_EQ(ex.collects, s.schedule.rounds());
  EXPECT_EQ(ex.starts, 1);
  EXPECT_EQ(ex.finishes, 1);
  EXPECT_EQ(rec.events.back(), "finish");
  EXPECT_EQ(r.run(), RunnerOutcome::kCompleted);  // already done
}

TEST(DriverRunner, RunReturnsStoppedWhenTheTokenIsStopped) {
  const config::Config cfg = two_agent_config(4);
  const Session s(cfg, {run_named(cfg, "fast_diffusion")});
  {
    SCOPED_TRACE("stopped before the start");
    EchoExchange ex(1);
    core::AgentRunner r(0, s.schedule, s.factory(0), ex);
    core::StopSource src;
    src.request_stop();
    EXPECT_EQ(r.run(src.token()), RunnerOutcome::kStopped);
    EXPECT_EQ(r.outcome(), RunnerOutcome::kStopped);
    EXPECT_EQ(r.exchange_status(), ExchangeStatus::kStopped);
    EXPECT_EQ(r.phase(), RunnerPhase::kDone);
    EXPECT_EQ(ex.publishes, 0);
  }
  {
    SCOPED_TRACE("stopped at the end of epoch 2");
    EchoExchange ex(1);
    core::AgentRunner r(0, s.schedule, s.factory(0), ex);
    core::StopSource src;
    struct StopAt : core::RunnerObserver {
      core::StopSource* src;
      explicit StopAt(core::StopSource* s) : src(s) {}
      void on_epoch_end(const core::AgentRunner& r) override {
        if (r.algorithm()->epoch() == 2) src->request_stop();
      }
    } stop_at(&src);
    r.add_observer(stop_at);
    EXPECT_EQ(r.run(src.token()), RunnerOutcome::kStopped);
    EXPECT_EQ(r.exchange_status(), ExchangeStatus::kStopped);
    EXPECT_EQ(r.algorithm()->epoch(), 2);
    EXPECT_EQ(r.rounds_done(), 2 * s.schedule.iterations);
    EXPECT_EQ(ex.publishes, 2 * s.schedule.iterations);  // no round after the stop
    EXPECT_EQ(ex.finishes, 0);
  }
  {
    SCOPED_TRACE("a default token never stops");
    EchoExchange ex(1);
    core::AgentRunner r(0, s.schedule, s.factory(0), ex);
    EXPECT_EQ(r.run(core::StopToken{}), RunnerOutcome::kCompleted);
  }
}

TEST(DriverRunner, RunRefusesANonBlockingExchange) {
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);  // agent 1 never starts: agent 0's start is pending
  core::AgentRunner r(0, s.schedule, s.factory(0), net.endpoint(0));
  EXPECT_THROW(r.run(), core::InvalidArgument);
}

TEST(DriverRunner, SendAndReceiveOutOfTurnThrow) {
  const config::Config cfg = two_agent_config(1);
  const Session s(cfg, {run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net);
  core::AgentRunner& a = *rs[0];
  core::AgentRunner& b = *rs[1];
  auto message = [](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const core::InvalidArgument& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_EQ(message([&] { a.send(); }), "agent 0: send() out of turn");     // kStarting
  EXPECT_EQ(message([&] { a.receive(); }), "agent 0: receive() out of turn");
  a.step();
  b.step();
  a.step();
  ASSERT_EQ(a.phase(), RunnerPhase::kSend);
  EXPECT_THROW(a.receive(), core::InvalidArgument);
  EXPECT_EQ(net.counts(0).collects, 0);
  EXPECT_EQ(a.send(), RunnerOutcome::kRunning);
  ASSERT_EQ(a.phase(), RunnerPhase::kReceive);
  EXPECT_THROW(a.send(), core::InvalidArgument);
  EXPECT_EQ(net.counts(0).publishes, 1);
  EXPECT_THROW(a.position(), core::InvalidArgument);  // in the middle of a round
  // The lockstep halves drive a session to its end as well.
  EXPECT_EQ(b.send(), RunnerOutcome::kRunning);
  for (int i = 0; i < s.schedule.iterations; ++i) {
    if (i > 0) {
      EXPECT_EQ(a.send(), RunnerOutcome::kRunning);
      EXPECT_EQ(b.send(), RunnerOutcome::kRunning);
    }
    EXPECT_EQ(a.receive(), RunnerOutcome::kRunning);
    EXPECT_EQ(b.receive(), RunnerOutcome::kRunning);
  }
  EXPECT_EQ(a.phase(), RunnerPhase::kFinishing);
  EXPECT_THROW(a.send(), core::InvalidArgument);
  EXPECT_THROW(a.receive(), core::InvalidArgument);
  ASSERT_TRUE(drive(rs));
  EXPECT_EQ(a.outcome(), RunnerOutcome::kCompleted);
  EXPECT_THROW(a.send(), core::InvalidArgument);  // kDone
  EXPECT_THROW(b.receive(), core::InvalidArgument);
}

/// Saves every agent's position() at every checkpoint of an uninterrupted session, and at the
/// given mid-epoch rounds (taken by the driver between rounds), then resumes a fresh set of
/// runners from each and compares every later run's final theta bit for bit.
void expect_resume_is_bit_identical(const Session& s, const std::vector<IterationTag>& mid_rounds) {
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  const auto ref = reference_thetas(s, opt);
  struct Saved {
    std::string what;
    std::vector<core::RunnerPosition> positions;  // per agent
  };
  std::vector<Saved> saved;
  {
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net, opt);
    std::vector<std::unique_ptr<Recorder>> recs;
    for (auto& r : rs) {
      recs.push_back(std::make_unique<Recorder>());
      r->add_observer(*recs.back());
    }
    for (const IterationTag& t : mid_rounds) {
      ASSERT_TRUE(drive(rs, [&] {
        for (const auto& r : rs)
          if (r->phase() != RunnerPhase::kSend || r->tag() != t) return false;
        return true;
      })) << t.str();
      ASSERT_EQ(rs[0]->tag(), t);
      Saved sv{"between rounds at " + t.str(), {}};
      for (const auto& r : rs) sv.positions.push_back(r->position());
      saved.push_back(std::move(sv));
    }
    ASSERT_TRUE(drive(rs));
    const std::size_t n = recs[0]->checkpoints.size();
    ASSERT_EQ(n, static_cast<std::size_t>(s.schedule.runs * s.schedule.epochs));
    for (std::size_t i = 0; i < n; ++i) {
      Saved sv{"checkpoint " + std::to_string(i), {}};
      for (const auto& rec : recs) sv.positions.push_back(rec->checkpoints[i]);
      saved.push_back(std::move(sv));
    }
    // Taking positions mid-session does not disturb the session.
    for (std::size_t k = 0; k < recs.size(); ++k)
      for (const auto& [run, th] : ref[k]) EXPECT_TRUE(same_bits(recs[k]->final_theta.at(run), th));
  }
  for (const Saved& sv : saved) {
    SCOPED_TRACE("resumed from " + sv.what + " (run " + std::to_string(sv.positions[0].run) + ")");
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net, opt);
    std::vector<std::unique_ptr<Recorder>> recs;
    for (std::size_t k = 0; k < rs.size(); ++k) {
      recs.push_back(std::make_unique<Recorder>());
      rs[k]->add_observer(*recs.back());
      rs[k]->resume(sv.positions[k]);
      if (!sv.positions[k].algorithm.empty()) {
        ASSERT_NE(rs[k]->algorithm(), nullptr);  // restored at once: tag() is the saved round
        EXPECT_TRUE(rs[k]->resumed());
      }
      EXPECT_EQ(rs[k]->position().run, sv.positions[k].run);
    }
    const IterationTag resumed_at = rs[0]->tag();
    ASSERT_TRUE(drive(rs));
    for (std::size_t k = 0; k < rs.size(); ++k) {
      SCOPED_TRACE("agent " + std::to_string(k));
      EXPECT_EQ(rs[k]->outcome(), RunnerOutcome::kCompleted);
      EXPECT_EQ(net.counts(static_cast<int>(k)).order_errors, 0);
      EXPECT_EQ(net.counts(static_cast<int>(k)).started_at, resumed_at);
      const std::int64_t first =
          resumed_at.run >= s.schedule.runs ? s.schedule.rounds() : s.schedule.index(resumed_at);
      EXPECT_EQ(rs[k]->rounds_done(), s.schedule.rounds() - first);
      const auto& events = recs[k]->events;
      if (!sv.positions[k].algorithm.empty()) {
        ASSERT_GE(events.size(), 2u);
        EXPECT_EQ(events[1], "run_start " + std::to_string(sv.positions[k].run) + " resumed");
      }
      for (std::uint32_t run = sv.positions[k].run; run < s.schedule.runs; ++run) {
        SCOPED_TRACE("run " + std::to_string(run));
        ASSERT_EQ(recs[k]->final_theta.count(run), 1u);
        EXPECT_TRUE(same_bits(recs[k]->final_theta.at(run), ref[k].at(run)));
      }
      EXPECT_EQ(recs[k]->final_theta.count(sv.positions[k].run - 1), 0u);  // earlier runs are not redone
    }
  }
}

TEST(DriverRunner, ResumeFromAnyCheckpointGivesTheSameBitsForAllThreeAlgorithms) {
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, cfg.algorithm.runs);  // fast_diffusion, gtd2, alg2 in one session
  ASSERT_EQ(s.schedule.runs, 3u);
  expect_resume_is_bit_identical(s, {{0, 1, 7}, {1, 0, 1}, {1, 2, 29}, {2, 1, 13}});
}

TEST(DriverRunner, ResumeEachAlgorithmAloneMidEpoch) {
  const config::Config cfg = two_agent_config(4);
  for (const auto& run : cfg.algorithm.runs) {
    SCOPED_TRACE(run.name);
    const Session s(cfg, {run});
    expect_resume_is_bit_identical(s, {{0, 0, 1}, {0, 2, 15}});
  }
}

TEST(DriverRunner, CheckpointIntervalIsEpochsCappedByRounds) {
  EXPECT_EQ(core::checkpoint_interval_rounds(1, 30, 1000), 30);
  EXPECT_EQ(core::checkpoint_interval_rounds(100, 30, 1000), 1000);
  EXPECT_EQ(core::checkpoint_interval_rounds(1, 30000, 1000), 1000);  // N = 60 000, B = 2
  EXPECT_EQ(core::checkpoint_interval_rounds(2, 30, 0), 60);          // no cap
  EXPECT_EQ(core::checkpoint_interval_rounds(0, 30, 0), 0);           // run ends only
  EXPECT_EQ(core::checkpoint_interval_rounds(0, 30, 7), 7);
  EXPECT_EQ(core::checkpoint_interval_rounds(INT64_MAX / 2, 30, 0), INT64_MAX);  // no overflow
  EXPECT_THROW(core::checkpoint_interval_rounds(-1, 30, 0), core::InvalidArgument);
  EXPECT_THROW(core::checkpoint_interval_rounds(1, 30, -1), core::InvalidArgument);
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  core::AgentRunner::Options opt;
  opt.checkpoint_max_rounds = -1;
  EXPECT_THROW(core::AgentRunner(0, s.schedule, s.factory(0), net.endpoint(0), opt), core::InvalidArgument);
}

TEST(DriverRunner, ACapShorterThanAnEpochPutsCheckpointsInsideEpochsThatResumeWithTheSameBits) {
  // J = 30 and at most 12 rounds apart: checkpoints at rounds 12, 24, ... of each run, between
  // two rounds of an epoch, plus the run end's. A restart resumes there with the same bits.
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "alg2")});
  ASSERT_EQ(s.schedule.iterations, 30);
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  opt.checkpoint_max_rounds = 12;
  const auto ref = reference_thetas(s);  // no checkpoints at all: the bits do not depend on them
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net, opt);
  std::vector<std::unique_ptr<Recorder>> recs;
  for (int k = 0; k < 2; ++k) {
    recs.push_back(std::make_unique<Recorder>(s.factory(k)));
    rs[static_cast<std::size_t>(k)]->add_observer(*recs.back());
  }
  ASSERT_TRUE(drive(rs));
  std::vector<std::string> want;
  for (std::uint32_t run = 0; run < 2; ++run) {
    for (int round = 12; round < 90; round += 12)
      want.push_back("checkpoint run=" + std::to_string(run) + " epoch=" + std::to_string(round / 30) +
                     " iteration=" + std::to_string(round % 30));
    want.push_back("checkpoint run=" + std::to_string(run + 1) + " empty");
  }
  for (int k = 0; k < 2; ++k) {
    std::vector<std::string> got;
    for (const auto& e : recs[static_cast<std::size_t>(k)]->events)
      if (e.rfind("checkpoint", 0) == 0) got.push_back(e);
    EXPECT_EQ(got, want) << "agent " << k;
    for (const auto& [run, th] : ref[static_cast<std::size_t>(k)])
      EXPECT_TRUE(same_bits(recs[static_cast<std::size_t>(k)]->final_theta.at(run), th));
  }
  // Resumed from every one of them (both agents from the same checkpoint index), every later
  // run ends with the uninterrupted session's bits.
  for (std::size_t i = 0; i < recs[0]->checkpoints.size(); ++i) {
    SCOPED_TRACE(want[i]);
    TestNetwork net2(s.sc.net.graph, s.schedule);
    auto rs2 = s.runners(net2, opt);
    std::vector<std::unique_ptr<Recorder>> recs2;
    for (std::size_t k = 0; k < 2; ++k) {
      recs2.push_back(std::make_unique<Recorder>());
      rs2[k]->add_observer(*recs2.back());
      rs2[k]->resume(recs[k]->checkpoints[i]);
    }
    ASSERT_TRUE(drive(rs2));
    for (std::size_t k = 0; k < 2; ++k) {
      EXPECT_EQ(rs2[k]->outcome(), RunnerOutcome::kCompleted);
      for (std::uint32_t run = recs[k]->checkpoints[i].run; run < s.schedule.runs; ++run)
        EXPECT_TRUE(same_bits(recs2[k]->final_theta.at(run), ref[k].at(run))) << "agent " << k << " run " << run;
    }
  }
  // The simulator's whole-epoch batch is refused for such runners rather than skipping their
  // checkpoints; with a cap of whole epochs it runs.
  for (const std::int64_t cap : {12, 60}) {
    SCOPED_TRACE(cap);
    sim::LockstepNetwork lnet(s.sc.net);
    std::vector<core::AgentRunner> a;
    a.reserve(2);
    core::AgentRunner::Options o;
    o.checkpoint_every_epochs = 1;
    o.checkpoint_max_rounds = cap;
    for (int k = 0; k < 2; ++k) a.emplace_back(k, s.schedule, s.factory(k), lnet.endpoint(k), o);
    for (auto& r : a) r.step();  // the start barrier
    if (cap == 12) {
      EXPECT_THROW(core::AgentRunner::lockstep_epoch(a.data(), a.size()), core::InvalidArgument);
    } else {
      EXPECT_EQ(core::AgentRunner::lockstep_epoch(a.data(), a.size()), 2u);
      EXPECT_EQ(a[0].tag(), (IterationTag{0, 1, 0}));
    }
  }
}

TEST(DriverRunner, ResumeAtTheEndGoesStraightToTheEndBarrier) {
  const config::Config cfg = two_agent_config(2);
  const Session s(cfg, {run_named(cfg, "gtd2"), run_named(cfg, "alg2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net);
  Recorder rec;
  rs[0]->add_observer(rec);
  for (auto& r : rs) r->resume(core::RunnerPosition{2, {}, {}, {}, {}});
  EXPECT_EQ(rs[0]->tag(), s.schedule.tag(s.schedule.rounds()));
  ASSERT_TRUE(drive(rs));
  EXPECT_EQ(rs[0]->outcome(), RunnerOutcome::kCompleted);
  EXPECT_EQ(rec.events, (std::vector<std::string>{"start", "finish"}));
  EXPECT_EQ(rs[0]->algorithm(), nullptr);  // no run was built
  EXPECT_EQ(net.counts(0).publishes, 0);
  EXPECT_EQ(rs[0]->rounds_done(), 0);
  EXPECT_EQ(net.counts(0).started_at, s.schedule.tag(s.schedule.rounds()));
}

TEST(DriverRunner, ResumeRejectsPositionsPastTheEndAndForeignStates) {
  const config::Config cfg = two_agent_config(4);
  const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
  // A real mid-run state (epoch 3 of run 0) to reuse.
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  std::vector<core::RunnerPosition> epoch3;
  {
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net, opt);
    Recorder rec0, rec1;
    rs[0]->add_observer(rec0);
    rs[1]->add_observer(rec1);
    ASSERT_TRUE(drive(rs));
    epoch3 = {rec0.checkpoints[2], rec1.checkpoints[2]};
    ASSERT_EQ(epoch3[0].run, 0u);
    ASSERT_FALSE(epoch3[0].algorithm.empty());
  }
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto fresh = [&](core::RoundSchedule schedule, int k = 0) {
    return std::make_unique<core::AgentRunner>(k, schedule, s.factory(k), net.endpoint(k));
  };
  EXPECT_THROW(fresh(s.schedule)->resume(core::RunnerPosition{3, {}, {}, {}, {}}), core::StateError);
  EXPECT_THROW(fresh(s.schedule)->resume(core::RunnerPosition{1000, {}, {}, {}, {}}), core::StateError);
  EXPECT_THROW(fresh(s.schedule)->resume(core::RunnerPosition{2, epoch3[0].algorithm, {}, {}, {}}), core::StateError);
  // A state whose epoch is past the end of this schedule's runs.
  EXPECT_THROW(fresh(core::RoundSchedule{2, 3, s.schedule.iterations})->resume(epoch3[0]), core::StateError);
  // Another agent's state, another algorithm's state, garbage.
  EXPECT_THROW(fresh(s.schedule, 1)->resume(epoch3[0]), core::StateError);
  EXPECT_THROW(fresh(s.schedule)->resume(core::RunnerPosition{1, epoch3[0].algorithm, {}, {}, {}}), core::StateError);
  EXPECT_THROW(fresh(s.schedule)->resume(core::RunnerPosition{0, {1, 2, 3, 4, 5}, {}, {}, {}}), core::StateError);
  // Valid: the state at epoch 3 of 4.
  auto ok = fresh(s.schedule);
  EXPECT_NO_THROW(ok->resume(epoch3[0]));
  EXPECT_EQ(ok->tag(), (IterationTag{0, 3, 0}));
  // resume() only before the first step.
  net.inject(0).start_status = ExchangeStatus::kOk;
  auto started = fresh(s.schedule);
  started->step();
  ASSERT_EQ(started->phase(), RunnerPhase::kSend);
  EXPECT_THROW(started->resume(core::RunnerPosition{}), core::InvalidArgument);
}

TEST(DriverRunner, ResumeAfterAPendingStartStepIsRefused) {
  // "Only before the first step": a step whose start barrier was deferred is a step too. The
  // exchange has been told the session starts at round 0, and must be called again with the
  // same resume round (NeighbourExchange::start), so a later resume() must be refused.
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "gtd2")});
  TestNetwork net(s.sc.net.graph, s.schedule);
  core::AgentRunner r(0, s.schedule, s.factory(0), net.endpoint(0));
  EXPECT_EQ(r.step(), RunnerOutcome::kRunning);
  ASSERT_TRUE(r.pending());  // agent 1 has not arrived
  ASSERT_EQ(net.counts(0).starts, 1);
  EXPECT_THROW(r.resume(core::RunnerPosition{1, {}, {}, {}, {}}), core::InvalidArgument);
}

TEST(DriverRunner, RefuseNonFiniteReportsDivergenceBeforeSending) {
  config::Config cfg = two_agent_config(3);
  config::RunConfig huge;
  huge.name = "fd";
  huge.kind = core::AlgorithmKind::kFastDiffusion;
  huge.steps.mu_theta = 1e150;
  huge.steps.mu_omega = 1e150;
  cfg.algorithm.runs = {huge};
  const Session s(cfg, cfg.algorithm.runs);

  struct Result {
    std::vector<RunnerOutcome> outcomes;
    std::vector<std::optional<core::DivergenceError>> div;
    std::vector<IterationTag> tags;
    std::vector<TestNetwork::Counts> counts;
    std::vector<std::vector<std::string>> events;
  };
  auto session = [&](bool refuse) {
    core::AgentRunner::Options opt;
    opt.refuse_non_finite = refuse;
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net, opt);
    std::vector<std::unique_ptr<Recorder>> recs;
    for (auto& r : rs) {
      recs.push_back(std::make_unique<Recorder>());
      r->add_observer(*recs.back());
    }
    EXPECT_TRUE(drive(rs));
    Result res;
    for (std::size_t k = 0; k < rs.size(); ++k) {
      res.outcomes.push_back(rs[k]->outcome());
      res.div.push_back(rs[k]->divergence());
      res.tags.push_back(rs[k]->tag());
      res.counts.push_back(net.counts(static_cast<int>(k)));
      res.events.push_back(recs[k]->events);
    }
    return res;
  };

  const Result on = session(true);
  int diverged = 0;
  for (std::size_t k = 0; k < 2; ++k) {
    SCOPED_TRACE("refusing agent " + std::to_string(k));
    EXPECT_EQ(on.counts[k].non_finite_published, 0);  // the transport never carried one
    if (on.outcomes[k] == RunnerOutcome::kDiverged) {
      ++diverged;
      ASSERT_TRUE(on.div[k].has_value());
      EXPECT_EQ(on.div[k]->agent(), static_cast<int>(k));
      EXPECT_EQ(on.div[k]->epoch(), on.tags[k].epoch);
      EXPECT_TRUE(std::isinf(on.div[k]->norm()));
      EXPECT_EQ(on.counts[k].abandons, 1);  // it told the neighbours
      EXPECT_EQ(on.events[k].back(), "run_end 0 diverged");
      // It stopped at a send: the round it refused was never published.
      EXPECT_EQ(on.counts[k].publishes, s.schedule.index(on.tags[k]));
    } else {
      EXPECT_EQ(on.outcomes[k], RunnerOutcome::kPeerLost);
      EXPECT_FALSE(on.div[k].has_value());
    }
    EXPECT_EQ(std::count(on.events[k].begin(), on.events[k].end(), "finish"), 0);
  }
  EXPECT_GE(diverged, 1);

  // Without the option the non-finite vectors travel, and the algorithm's epoch-end check
  // reports the divergence (at the last combine of an epoch), not earlier.
  const Result off = session(false);
  int off_diverged = 0, carried = 0;
  for (std::size_t k = 0; k < 2; ++k) {
    carried += off.counts[k].non_finite_published;
    if (off.outcomes[k] != RunnerOutcome::kDiverged) continue;
    ++off_diverged;
    ASSERT_TRUE(off.div[k].has_value());
    EXPECT_EQ(off.tags[k].iteration, s.schedule.iterations - 1);
    EXPECT_EQ(off.div[k]->epoch(), off.tags[k].epoch);
    for (std::size_t j = 0; j < 2; ++j)
      if (on.outcomes[j] == RunnerOutcome::kDiverged) {
        EXPECT_LE(on.div[j]->epoch(), off.div[k]->epoch());
      }
  }
  EXPECT_GE(off_diverged, 1);
  EXPECT_GT(carried, 0);
}

// =============================================================================================
// The simulator is K AgentRunners over a LockstepNetwork
// =============================================================================================

TEST(DriverSimulator, RunSimulationEqualsHandSteppedRunnersOverLockstepNetwork) {
  config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = 4;
  const problem::Scenario sc = problem::build_scenario(cfg);
  const int K = sc.K();
  ASSERT_EQ(K, 10);
  for (std::uint32_t i = 0; i < cfg.algorithm.runs.size(); ++i) {
    const config::RunConfig& run = cfg.algorithm.runs[i];
    SCOPED_TRACE(run.name);
    const problem::RunResult ref = sim::run_simulation(sc, cfg, run, i);
    ASSERT_FALSE(ref.diverged) << ref.error;
    ASSERT_EQ(ref.final_theta.size(), static_cast<std::size_t>(K));

    const core::RoundSchedule schedule{1, cfg.algorithm.epochs, sc.J()};
    sim::LockstepNetwork network(sc.net);
    std::vector<std::unique_ptr<core::AgentRunner>> rs;
    for (int k = 0; k < K; ++k)
      rs.push_back(std::make_unique<core::AgentRunner>(
          k, schedule,
          problem::algorithm_factory(cfg, {run}, k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, sc.net),
          network.endpoint(k)));
    // Lockstep by phases: every runner takes the same step, round by round.
    for (long guard = 0; guard < 1'000'000; ++guard) {
      bool all_done = true;
      for (auto& r : rs) {
        if (r->phase() == RunnerPhase::kDone) continue;
        all_done = false;
        const RunnerOutcome o = r->step();
        ASSERT_EQ(o, r->phase() == RunnerPhase::kDone ? RunnerOutcome::kCompleted : RunnerOutcome::kRunning);
        ASSERT_FALSE(r->pending());
      }
      if (all_done) break;
    }
    for (int k = 0; k < K; ++k) {
      SCOPED_TRACE("agent " + std::to_string(k));
      const auto& r = *rs[static_cast<std::size_t>(k)];
      EXPECT_EQ(r.outcome(), RunnerOutcome::kCompleted);
      EXPECT_EQ(r.rounds_done(), schedule.rounds());
      EXPECT_TRUE(same_bits(to_vector(r.algorithm()->theta()), to_vector(ref.final_theta[static_cast<std::size_t>(k)])));
    }
  }
}

TEST(DriverSimulator, LockstepEpochIsSendsThenReceivesOneByOneAlsoWhenAnAgentDiverges) {
  // AgentRunner::lockstep_epoch (the simulator's path) against the same runners stepped with
  // send()/receive() one by one: the same bits, phases, tags and diverged agent, every epoch.
  for (const bool diverging : {false, true}) {
    SCOPED_TRACE(diverging ? "a run that diverges" : "a normal run");
    config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
    cfg.algorithm.epochs = 6;
    config::RunConfig run = cfg.algorithm.runs.at(0);
    if (diverging) run.steps.mu_theta *= 1e7;  // blows up within a few epochs
    const problem::Scenario sc = problem::build_scenario(cfg);
    const int K = sc.K();
    const core::RoundSchedule schedule{1, cfg.algorithm.epochs, sc.J()};
    sim::LockstepNetwork net_a(sc.net), net_b(sc.net);
    std::vector<core::AgentRunner> a, b;
    a.reserve(K);
    b.reserve(K);
    for (int k = 0; k < K; ++k) {
      const auto f = problem::algorithm_factory(cfg, {run}, k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, sc.net);
      a.emplace_back(k, schedule, f, net_a.endpoint(k));
      b.emplace_back(k, schedule, f, net_b.endpoint(k));
    }
    // Before the start barrier, the runners are not about to send: refused, not guessed at.
    EXPECT_THROW(core::AgentRunner::lockstep_epoch(a.data(), a.size()), core::InvalidArgument);
    for (int k = 0; k < K; ++k) {
      a[k].step();
      b[k].step();
    }
    std::size_t diverged_a = a.size(), diverged_b = b.size();
    for (std::int64_t e = 0; e < cfg.algorithm.epochs && diverged_a == a.size(); ++e) {
      SCOPED_TRACE("epoch " + std::to_string(e));
      diverged_a = core::AgentRunner::lockstep_epoch(a.data(), a.size());
      for (int i = 0; i < sc.J() && diverged_b == b.size(); ++i) {
        for (auto& r : b) r.send();
        for (std::size_t k = 0; k < b.size(); ++k)
          if (b[k].receive() == RunnerOutcome::kDiverged) {
            diverged_b = k;
            break;
          }
      }
      ASSERT_EQ(diverged_a, diverged_b);
      for (int k = 0; k < K; ++k) {
        SCOPED_TRACE("agent " + std::to_string(k));
        EXPECT_EQ(a[k].phase(), b[k].phase());
        EXPECT_EQ(a[k].tag(), b[k].tag());
        EXPECT_EQ(a[k].outcome(), b[k].outcome());
        EXPECT_TRUE(same_bits(to_vector(a[k].algorithm()->theta()), to_vector(b[k].algorithm()->theta())));
      }
    }
    EXPECT_EQ(diverged_a != a.size(), diverging);
  }
}

TEST(DriverSimulator, InterleavedSteppingOverACopyingNetworkGivesTheSameBits) {
  // Not lockstep: each agent is stepped on its own and waits (kPending) for its neighbours.
  config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = 3;
  const Session s(cfg, {run_named(cfg, "fast_diffusion")});
  const problem::RunResult ref = sim::run_simulation(s.sc, cfg, s.runs[0], 0);
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net);
  // Step in reverse agent order, agent k three times per pass, to be far from lockstep.
  for (long guard = 0; guard < 10'000'000; ++guard) {
    bool all_done = true;
    for (int k = s.K() - 1; k >= 0; --k) {
      auto& r = *rs[static_cast<std::size_t>(k)];
      for (int i = 0; i < 1 + k % 3 && r.phase() != RunnerPhase::kDone; ++i) r.step();
      if (r.phase() != RunnerPhase::kDone) all_done = false;
    }
    if (all_done) break;
  }
  for (int k = 0; k < s.K(); ++k) {
    SCOPED_TRACE("agent " + std::to_string(k));
    EXPECT_EQ(rs[static_cast<std::size_t>(k)]->outcome(), RunnerOutcome::kCompleted);
    EXPECT_EQ(net.counts(k).order_errors, 0);
    EXPECT_TRUE(same_bits(to_vector(rs[static_cast<std::size_t>(k)]->algorithm()->theta()),
                          to_vector(ref.final_theta[static_cast<std::size_t>(k)])));
  }
}

// =============================================================================================
// Agent checkpoint payload
// =============================================================================================

const double kDenorm = std::numeric_limits<double>::denorm_min();
const double kMax = std::numeric_limits<double>::max();

std::vector<double> extremes() {
  return {-0.0,
          0.0,
          kDenorm,
          -kDenorm,
          std::numeric_limits<double>::min() / 3.0,  // another subnormal
          std::numeric_limits<double>::min(),
          kMax,
          std::numeric_limits<double>::lowest(),
          std::numeric_limits<double>::epsilon(),
          1.0 + std::numeric_limits<double>::epsilon(),
          -1.0 / 3.0,
          std::nextafter(1.0, 0.0)};
}

agent::AgentCheckpoint sample_checkpoint() {
  agent::AgentCheckpoint c;
  c.fingerprint = 0xFEDCBA9876543210ull;  // high bit set
  c.run_id = "ckpt-run_1.x";
  c.agent = 7;
  c.complete = true;
  c.position.run = 2;
  for (int i = 0; i < 300; ++i) c.position.algorithm.push_back(static_cast<std::uint8_t>((i * 37) & 0xFF));
  c.position.algorithm[0] = 0x00;
  c.position.algorithm[1] = 0xFF;
  c.position.agreed = {3.2005289128100006e-09, std::numeric_limits<double>::max()};
  c.exchange.sent_first = 1234567890123ll;
  c.exchange.sent = {extremes(), {1.5, -2.5}, {}};
  net::PeerProtocol::State::Lane l1;
  l1.agent = 3;
  l1.first = 99;
  l1.rounds = {{kDenorm, -0.0}, {}, {kMax, 42.0}};
  net::PeerProtocol::State::Lane l2;
  l2.agent = 11;
  l2.first = 0;
  net::PeerProtocol::State::Lane l3;
  l3.agent = 12;
  l3.first = -1;
  l3.rounds = {{}, {}};
  c.exchange.received = {l1, l2, l3};
  report::AgentRunResult r0;
  r0.name = "fast_diffusion";
  r0.kind = core::AlgorithmKind::kFastDiffusion;
  r0.theta_per_epoch = {{0.0, 0.0, 0.0}, extremes()};  // not encoded: the journal holds them
  r0.seconds = 1.25;
  r0.iterations = (1ll << 40) + 3;
  report::AgentRunResult r1;
  r1.name = "gtd2 \"quoted\"";
  r1.kind = core::AlgorithmKind::kGtd2;
  r1.diverged = true;
  r1.error = "agent 7 diverged at epoch 3 (norm inf)";
  r1.seconds = 0.0;
  r1.iterations = 0;
  report::AgentRunResult r2;
  r2.name = "alg2";
  r2.kind = core::AlgorithmKind::kAlg2;
  r2.seconds = 1e-300;
  r2.iterations = 1;
  c.runs = {r0, r1, r2};
  c.recorded = {3, 4000000000ull, 0};  // thetas live in the results journal
  c.journal_records = 4000000003ull;
  c.journal_chain = 0xF00DFACE12345678ull;
  return c;
}

void expect_same_checkpoint(const agent::AgentCheckpoint& a, const agent::AgentCheckpoint& b) {
  EXPECT_EQ(a.fingerprint, b.fingerprint);
  EXPECT_EQ(a.run_id, b.run_id);
  EXPECT_EQ(a.agent, b.agent);
  EXPECT_EQ(a.complete, b.complete);
  EXPECT_EQ(a.position.run, b.position.run);
  EXPECT_EQ(a.position.algorithm, b.position.algorithm);
  EXPECT_EQ(a.position.agreed, b.position.agreed);  // bit for bit (operator== on doubles, none NaN)
  EXPECT_TRUE(test::same_exchange_state(a.exchange, b.exchange));
  ASSERT_EQ(a.runs.size(), b.runs.size());
  for (std::size_t i = 0; i < a.runs.size(); ++i) {
    SCOPED_TRACE("run " + std::to_string(i));
    const auto& x = a.runs[i];
    const auto& y = b.runs[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.kind, y.kind);
    EXPECT_EQ(x.diverged, y.diverged);
    EXPECT_EQ(x.error, y.error);
    EXPECT_EQ(bits(x.seconds), bits(y.seconds));
    EXPECT_EQ(x.iterations, y.iterations);
    EXPECT_TRUE(y.theta_per_epoch.empty());  // not in the checkpoint
  }
  EXPECT_EQ(a.recorded, b.recorded);
  EXPECT_EQ(a.journal_records, b.journal_records);
  EXPECT_EQ(a.journal_chain, b.journal_chain);
}

std::string state_error_of(const std::vector<std::uint8_t>& bytes, bool data_copy = false) {
  try {
    if (data_copy)
      agent::decode_data_copy(bytes);
    else
      agent::decode_checkpoint(bytes);
  } catch (const core::StateError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("not a StateError: ") + e.what();
  }
  return "";
}

void expect_one_line_state_error(const std::vector<std::uint8_t>& bytes, bool data_copy = false) {
  const std::string m = state_error_of(bytes, data_copy);
  EXPECT_FALSE(m.empty()) << "decoded without an error";
  EXPECT_EQ(m.rfind("not a StateError", 0), std::string::npos) << m;
  EXPECT_EQ(m.find('\n'), std::string::npos) << m;
}

TEST(DriverCheckpoint, EncodeDecodeKeepsEveryField) {
  const agent::AgentCheckpoint c = sample_checkpoint();
  const std::vector<std::uint8_t> bytes = agent::encode(c);
  const agent::AgentCheckpoint d = agent::decode_checkpoint(bytes);
  expect_same_checkpoint(c, d);
  EXPECT_EQ(agent::encode(d), bytes);  // deterministic
  // The defaults round-trip too.
  const agent::AgentCheckpoint empty;
  expect_same_checkpoint(empty, agent::decode_checkpoint(agent::encode(empty)));
}

TEST(DriverCheckpoint, RealRunnerPositionRoundTripsAndResumes) {
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "alg2")});
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net, opt);
  Recorder rec;
  rs[0]->add_observer(rec);
  ASSERT_TRUE(drive(rs));
  agent::AgentCheckpoint c;
  c.agent = 0;
  c.position = rec.checkpoints[0];
  const agent::AgentCheckpoint d = agent::decode_checkpoint(agent::encode(c));
  EXPECT_EQ(d.position.algorithm, c.position.algorithm);
  core::AgentRunner r(0, s.schedule, s.factory(0), net.endpoint(0));
  EXPECT_NO_THROW(r.resume(d.position));
  EXPECT_EQ(r.tag(), (IterationTag{0, 1, 0}));
}

/// config/small.yaml on a path of five agents (diameter 4), Fast Diffusion with auto steps.
config::Config auto_path_config(std::int64_t epochs) {
  config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.swarm.agents = 5;
  cfg.topology.kind = "explicit";
  cfg.topology.edges = {{0, 1}, {1, 2}, {2, 3}, {3, 4}};
  cfg.algorithm.epochs = epochs;
  config::RunConfig fd = run_named(cfg, "fast_diffusion");
  fd.auto_steps = true;
  fd.steps = core::StepSchedule{};
  cfg.algorithm.runs = {fd};
  return cfg;
}

std::vector<std::unique_ptr<core::AgentRunner>> agreeing_runners(const Session& s, TestNetwork& net,
                                                                 const core::RoundSchedule& schedule,
                                                                 std::int64_t checkpoint_every = 0) {
  std::vector<std::unique_ptr<core::AgentRunner>> rs;
  for (int k = 0; k < s.K(); ++k) {
    core::AgentRunner::Options o;
    o.checkpoint_every_epochs = checkpoint_every;
    o.agreement = problem::agreement_of(s.sc.agent_step_edges[static_cast<std::size_t>(k)]);
    o.agreement_dim = 6;
    rs.push_back(std::make_unique<core::AgentRunner>(k, schedule, s.factory(k), net.endpoint(k), o));
  }
  return rs;
}

TEST(DriverAgreement, DiameterManyRoundsGiveEveryAgentTheMinimumAndTheSimulatorsBits) {
  const config::Config cfg = auto_path_config(3);
  const Session s(cfg, cfg.algorithm.runs);
  ASSERT_EQ(problem::agreement_rounds(cfg, s.sc.net), 4);
  core::RoundSchedule schedule = s.schedule;
  schedule.agreement = 4;
  TestNetwork net(s.sc.net.graph, schedule);
  auto rs = agreeing_runners(s, net, schedule, 1);
  Recorder rec;
  rs[4]->add_observer(rec);
  ASSERT_TRUE(drive(rs));
  const std::vector<double> want = problem::agreement_of(*s.sc.step_edges);
  const problem::RunResult ref = sim::run_simulation(s.sc, cfg, cfg.algorithm.runs[0], 0);
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(rs[static_cast<std::size_t>(k)]->agreed(), want) << k;
    const auto th = rs[static_cast<std::size_t>(k)]->algorithm()->theta();
    for (int m = 0; m < 3; ++m) EXPECT_EQ(th(m), ref.final_theta[static_cast<std::size_t>(k)](m)) << k;
  }
  // 4 agreement rounds plus the run's: every round went through the exchange.
  EXPECT_EQ(net.counts(0).publishes, 4 + 3 * s.sc.J());
  // Checkpoints carry the agreed values; a runner resumed from one does not agree again.
  ASSERT_FALSE(rec.checkpoints.empty());
  EXPECT_EQ(rec.checkpoints[0].agreed, want);
  core::AgentRunner r(4, schedule, s.factory(4), net.endpoint(4),
                      core::AgentRunner::Options{0, false, problem::agreement_of(s.sc.agent_step_edges[4]), 6});
  r.resume(rec.checkpoints[0]);
  EXPECT_EQ(r.tag(), (IterationTag{0, 1, 0}));
  EXPECT_EQ(r.agreed(), want);
}

TEST(DriverAgreement, AfterRRoundsExactlyTheAgentsWithinRHopsOfTheMinimumHoldIt) {
  // Why the rounds must number the diameter: after r rounds an agent holds the minimum exactly
  // when an agent that owns it is at most r hops away on the path 0-1-2-3-4.
  const config::Config cfg = auto_path_config(1);
  const Session s(cfg, cfg.algorithm.runs);
  std::vector<int> owners;
  for (int k = 0; k < 5; ++k)
    if (s.sc.agent_step_edges[static_cast<std::size_t>(k)].omega == s.sc.step_edges->omega) owners.push_back(k);
  ASSERT_FALSE(owners.empty());
  int all_informed_at = -1;
  for (int rounds = 1; rounds <= 4; ++rounds) {
    core::RoundSchedule schedule = s.schedule;
    schedule.agreement = rounds;
    TestNetwork net(s.sc.net.graph, schedule);
    auto rs = agreeing_runners(s, net, schedule);
    ASSERT_TRUE(drive(rs));
    int informed = 0;
    for (int k = 0; k < 5; ++k) {
      int hops = 5;
      for (int o : owners) hops = std::min(hops, std::abs(o - k));
      const bool holds = rs[static_cast<std::size_t>(k)]->agreed()[1] == s.sc.step_edges->omega;
      EXPECT_EQ(holds, hops <= rounds) << "agent " << k << " after " << rounds << " rounds";
      informed += holds ? 1 : 0;
    }
    if (informed == 5 && all_informed_at < 0) all_informed_at = rounds;
  }
  EXPECT_GE(all_informed_at, 1);
}

TEST(DriverAgreement, PositionsDuringAndAfterTheRoundsAndBadOnes) {
  const config::Config cfg = auto_path_config(2);
  const Session s(cfg, cfg.algorithm.runs);
  core::RoundSchedule schedule = s.schedule;
  schedule.agreement = 4;
  TestNetwork net(s.sc.net.graph, schedule);
  auto rs = agreeing_runners(s, net, schedule);
  // Through the start barrier (it passes once every agent is there): a position before and
  // between agreement rounds is "not started".
  for (int i = 0; i < 10 && rs[0]->phase() == RunnerPhase::kStarting; ++i)
    for (auto& r : rs) r->step();
  EXPECT_EQ(rs[0]->phase(), RunnerPhase::kAgreeSend);
  EXPECT_EQ(rs[0]->tag(), (IterationTag{0, -1, 0}));
  const core::RunnerPosition p0 = rs[0]->position();
  EXPECT_TRUE(p0.agreed.empty());
  EXPECT_TRUE(p0.algorithm.empty());
  rs[0]->step();
  EXPECT_EQ(rs[0]->phase(), RunnerPhase::kAgreeReceive);
  EXPECT_THROW(rs[0]->position(), core::InvalidArgument);
  // A fresh runner resumed from "not started" agrees again, from the first round.
  const auto opts = core::AgentRunner::Options{0, false, problem::agreement_of(s.sc.agent_step_edges[0]), 6};
  core::AgentRunner again(0, schedule, s.factory(0), net.endpoint(0), opts);
  again.resume(p0);
  EXPECT_EQ(again.tag(), (IterationTag{0, -1, 0}));
  // A state past the rounds without agreed values, or with the wrong number of them.
  ASSERT_TRUE(drive(rs));
  core::RunnerPosition done;
  {
    TestNetwork net2(s.sc.net.graph, schedule);
    auto rs2 = agreeing_runners(s, net2, schedule, 1);
    Recorder rec;
    rs2[0]->add_observer(rec);
    ASSERT_TRUE(drive(rs2));
    done = rec.checkpoints.at(0);
  }
  core::RunnerPosition no_agreed = done;
  no_agreed.agreed.clear();
  EXPECT_THROW(core::AgentRunner(0, schedule, s.factory(0), net.endpoint(0), opts).resume(no_agreed), core::StateError);
  core::RunnerPosition three = done;
  three.agreed.push_back(1.0);
  EXPECT_THROW(core::AgentRunner(0, schedule, s.factory(0), net.endpoint(0), opts).resume(three), core::StateError);
  // Options that cannot work are refused at construction.
  core::AgentRunner::Options bad = opts;
  bad.agreement_dim = 1;
  EXPECT_THROW(core::AgentRunner(0, schedule, s.factory(0), net.endpoint(0), bad), core::InvalidArgument);
  bad = opts;
  bad.agreement = {};
  EXPECT_THROW(core::AgentRunner(0, schedule, s.factory(0), net.endpoint(0), bad), core::InvalidArgument);
  bad = opts;
  bad.agreement[0] = INFINITY;
  EXPECT_THROW(core::AgentRunner(0, schedule, s.factory(0), net.endpoint(0), bad), core::InvalidArgument);
}

TEST(DriverCheckpoint, ANonFiniteAgreedValueIsRefused) {
  agent::AgentCheckpoint c = sample_checkpoint();
  c.position.agreed = {1.0, std::numeric_limits<double>::quiet_NaN()};
  EXPECT_THROW(agent::decode_checkpoint(agent::encode(c)), core::StateError);
}

TEST(DriverCheckpoint, GarbageTruncatedAndOtherSchemasThrowStateError) {
  expect_one_line_state_error({});
  expect_one_line_state_error({0xde, 0xad, 0xbe, 0xef, 0x00, 0x01});
  expect_one_line_state_error(std::vector<std::uint8_t>(64, 0xFF));
  // Valid CBOR of the wrong shape.
  expect_one_line_state_error(nlohmann::json::to_cbor(nlohmann::json(5)));
  expect_one_line_state_error(nlohmann::json::to_cbor(nlohmann::json::array({1, 2, 3})));
  expect_one_line_state_error(nlohmann::json::to_cbor(nlohmann::json{{"schema", 1}}));

  const std::vector<std::uint8_t> bytes = agent::encode(sample_checkpoint());
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    SCOPED_TRACE("truncated to " + std::to_string(n) + " of " + std::to_string(bytes.size()) + " bytes");
    expect_one_line_state_error(std::vector<std::uint8_t>(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(n)));
    if (::testing::Test::HasFailure()) break;
  }

  nlohmann::json j = nlohmann::json::from_cbor(bytes);
  for (int schema : {0, 1, 99}) {  // 1: thetas inside, before the results journal
    j["schema"] = schema;
    const std::string m = state_error_of(nlohmann::json::to_cbor(j));
    EXPECT_NE(m.find("schema " + std::to_string(schema)), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  j["schema"] = 2;
  ASSERT_EQ(state_error_of(nlohmann::json::to_cbor(j)), "");  // the edited copy is otherwise valid
  // A packed vector list that is not byte strings, not a whole number of doubles, or whose
  // lengths disagree with its values.
  nlohmann::json bad = j;
  bad["exchange"]["sent"]["values"] = "text";
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  bad = j;
  bad["exchange"]["sent"]["values"] = nlohmann::json::binary(std::vector<std::uint8_t>{1, 2, 3});
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  bad = j;
  bad["exchange"]["sent"]["lengths"] = nlohmann::json::binary(std::vector<std::uint8_t>{255, 255, 255, 255});
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  bad = j;
  bad["exchange"]["sent"] = nlohmann::json::array();
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  bad = j;
  bad["runs"][0]["algorithm"] = "td0";
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  bad = j;
  bad.erase("runs");
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  // The journal's count must be the runs' counts summed.
  bad = j;
  bad["journal"]["records"] = 4000000002ull;
  EXPECT_NE(state_error_of(nlohmann::json::to_cbor(bad)).find("journal count"), std::string::npos);
  bad = j;
  bad.erase("journal");
  expect_one_line_state_error(nlohmann::json::to_cbor(bad));
  // A dataset copy is not a checkpoint, and the other way round.
  expect_one_line_state_error(agent::encode(agent::DataCopy{}));
  expect_one_line_state_error(bytes, /*data_copy=*/true);
}

TEST(DriverCheckpoint, DataCopyRoundTrip) {
  const config::Config cfg = two_agent_config(1);
  const problem::Scenario sc = problem::build_scenario(cfg);
  agent::DataCopy d;
  d.fingerprint = 0x8000000000000001ull;
  d.run_id = "small";
  d.data = sc.raw[1];
  ASSERT_GT(d.data.size(), 0);
  d.data.behaviour.push_back(-0.0);  // extremes survive as bits
  d.data.behaviour.push_back(kDenorm);
  const agent::DataCopy e = agent::decode_data_copy(agent::encode(d));
  EXPECT_EQ(e.fingerprint, d.fingerprint);
  EXPECT_EQ(e.run_id, d.run_id);
  EXPECT_EQ(e.data.agent, 1);
  EXPECT_EQ(e.data.state_dim, d.data.state_dim);
  EXPECT_EQ(e.data.action_dim, d.data.action_dim);
  EXPECT_TRUE(same_bits(e.data.behaviour, d.data.behaviour));
  EXPECT_TRUE(same_bits(e.data.states, d.data.states));
  EXPECT_TRUE(same_bits(e.data.actions, d.data.actions));
  EXPECT_TRUE(same_bits(e.data.rewards, d.data.rewards));
  EXPECT_TRUE(same_bits(e.data.next_states, d.data.next_states));
  // Garbage, truncation and an inconsistent dataset are StateErrors.
  expect_one_line_state_error({1, 2, 3}, true);
  const auto bytes = agent::encode(d);
  expect_one_line_state_error(std::vector<std::uint8_t>(bytes.begin(), bytes.end() - 1), true);
  agent::DataCopy broken = d;
  broken.data.rewards.pop_back();
  expect_one_line_state_error(agent::encode(broken), true);
  broken = d;
  broken.data.states[0] = std::nan("");
  expect_one_line_state_error(agent::encode(broken), true);
}

TEST(DriverCheckpoint, FingerprintIsStableAndDiffersForDifferentTexts) {
  // The first 8 bytes of SHA-256, big-endian: known digests.
  EXPECT_EQ(config::fingerprint_of(""), 0xe3b0c44298fc1c14ull);
  EXPECT_EQ(config::fingerprint_of("abc"), 0xba7816bf8f01cfeaull);
  const config::Config a = config::load_config(kConfigDir + "/small.yaml");
  const config::Config b = config::load_config(kConfigDir + "/small.yaml");
  const std::string text = config::canonical_text(a);
  EXPECT_EQ(config::fingerprint_of(text), config::fingerprint_of(config::canonical_text(b)));
  EXPECT_EQ(config::fingerprint_of(text), config::fingerprint_of(text));
  std::string changed = text;
  changed.back() = changed.back() == 'x' ? 'y' : 'x';
  EXPECT_NE(config::fingerprint_of(text), config::fingerprint_of(changed));
  EXPECT_NE(config::fingerprint_of(text), config::fingerprint_of(text + "\n"));
  config::Config c = a;
  c.swarm.seed += 1;
  EXPECT_NE(config::fingerprint_of(text), config::fingerprint_of(config::canonical_text(c)));
}

// =============================================================================================
// Agent results file
// =============================================================================================

report::AgentResults sample_results() {
  report::AgentResults r;
  r.agent = 4;
  r.run_id = "results-run";
  r.degree = 3;
  r.writer_matched = 3;
  r.reader_matched = 5;
  r.writer_matched_at_end = 2;
  r.reader_matched_at_end = 1;
  r.starts = 3;
  r.exit_code = 4;
  r.counters = {{"published", 120}, {"duplicates", 7}, {"nested", {{"x", 1.5}}}};
  report::AgentRunResult a;
  a.name = "fast_diffusion";
  a.kind = core::AlgorithmKind::kFastDiffusion;
  a.theta_per_epoch = {{0.0, 0.0, 0.0}, {-0.0, kDenorm, kMax}, {-7.1, 1.0 / 3.0, std::numeric_limits<double>::lowest()}};
  a.seconds = 2.5;
  a.iterations = 600;
  report::AgentRunResult b;
  b.name = "alg2";
  b.kind = core::AlgorithmKind::kAlg2;
  b.diverged = true;
  b.error = "agent 4 diverged at epoch 1";
  b.theta_per_epoch = {{0.0, 0.0, 0.0}, {std::numeric_limits<double>::infinity(), std::nan(""), -kDenorm}};
  b.seconds = 0.125;
  b.iterations = 31;
  report::AgentRunResult c;  // a run that never started
  c.name = "gtd2";
  c.kind = core::AlgorithmKind::kGtd2;
  r.runs = {a, b, c};
  return r;
}

void expect_same_results(const report::AgentResults& x, const report::AgentResults& y) {
  EXPECT_EQ(x.agent, y.agent);
  EXPECT_EQ(x.run_id, y.run_id);
  EXPECT_EQ(x.degree, y.degree);
  EXPECT_EQ(x.writer_matched, y.writer_matched);
  EXPECT_EQ(x.reader_matched, y.reader_matched);
  EXPECT_EQ(x.writer_matched_at_end, y.writer_matched_at_end);
  EXPECT_EQ(x.reader_matched_at_end, y.reader_matched_at_end);
  EXPECT_EQ(x.starts, y.starts);
  EXPECT_EQ(x.exit_code, y.exit_code);
  EXPECT_EQ(x.counters, y.counters);
  ASSERT_EQ(x.runs.size(), y.runs.size());
  for (std::size_t i = 0; i < x.runs.size(); ++i) {
    SCOPED_TRACE("run " + std::to_string(i));
    EXPECT_EQ(x.runs[i].name, y.runs[i].name);
    EXPECT_EQ(x.runs[i].kind, y.runs[i].kind);
    EXPECT_EQ(x.runs[i].diverged, y.runs[i].diverged);
    EXPECT_EQ(x.runs[i].error, y.runs[i].error);
    EXPECT_EQ(bits(x.runs[i].seconds), bits(y.runs[i].seconds));
    EXPECT_EQ(x.runs[i].iterations, y.runs[i].iterations);
    ASSERT_EQ(x.runs[i].theta_per_epoch.size(), y.runs[i].theta_per_epoch.size());
    for (std::size_t e = 0; e < x.runs[i].theta_per_epoch.size(); ++e)
      EXPECT_TRUE(same_bits(x.runs[i].theta_per_epoch[e], y.runs[i].theta_per_epoch[e])) << "epoch " << e;
  }
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("fdpe-driver-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

TEST(DriverAgentResults, JsonRoundTripIsHexExact) {
  const report::AgentResults r = sample_results();
  const nlohmann::json j = r;
  const auto& run0 = j.at("runs").at(0);
  EXPECT_EQ(run0.at("algorithm").get<std::string>(), "fast_diffusion");
  EXPECT_EQ(run0.at("epochs_completed").get<int>(), 2);
  EXPECT_EQ(run0.at("iterations_per_s").get<double>(), 240.0);
  EXPECT_EQ(run0.at("final_theta_hex").at(1).get<std::string>(), report::double_hex(1.0 / 3.0));
  EXPECT_EQ(run0.at("theta_hex_per_epoch").at(1).at(0).get<std::string>(), "8000000000000000");  // -0.0
  EXPECT_EQ(run0.at("theta_hex_per_epoch").at(1).at(1).get<std::string>(), "0000000000000001");  // smallest subnormal
  EXPECT_FALSE(j.at("runs").at(2).contains("final_theta"));  // no epochs: no final theta
  expect_same_results(r, j.get<report::AgentResults>());
  // Through text as well (the NaN and infinity of the diverged run survive as hex).
  expect_same_results(r, nlohmann::json::parse(j.dump()).get<report::AgentResults>());
}

TEST(DriverAgentResults, WriteIsAtomicAndReadsBack) {
  const fs::path dir = temp_dir("results");
  const fs::path path = dir / "agents" / "agent-4.json";  // parent folders do not exist yet
  const report::AgentResults r = sample_results();
  report::write_agent_results(path, r);
  ASSERT_TRUE(fs::is_regular_file(path));
  {
    std::ifstream in(path);
    nlohmann::json parsed;
    EXPECT_NO_THROW(parsed = nlohmann::json::parse(in));
    EXPECT_EQ(parsed.at("agent").get<int>(), 4);
  }
  expect_same_results(r, report::read_agent_results(path));
  // Replacing it leaves exactly one file (no temporaries) with the new content.
  report::AgentResults r2 = r;
  r2.exit_code = 0;
  r2.starts = 4;
  report::write_agent_results(path, r2);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(path.parent_path())) names.push_back(e.path().filename().string());
  EXPECT_EQ(names, (std::vector<std::string>{"agent-4.json"}));
  expect_same_results(r2, report::read_agent_results(path));
  fs::remove_all(dir);
}

TEST(DriverAgentResults, ReadErrorsNameThePath) {
  const fs::path dir = temp_dir("results-bad");
  fs::create_directories(dir);
  auto error_of = [](const fs::path& p) -> std::string {
    try {
      report::read_agent_results(p);
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  };
  const fs::path missing = dir / "agent-9.json";
  EXPECT_EQ(error_of(missing), missing.string() + ": missing (the agent did not finish)");
  const fs::path bad = dir / "bad.json";
  std::ofstream(bad) << "{\"agent\": 1, ";
  const std::string m = error_of(bad);
  EXPECT_EQ(m.rfind(bad.string() + ": ", 0), 0u) << m;
  EXPECT_NE(m, bad.string() + ": missing (the agent did not finish)");
  const fs::path incomplete = dir / "incomplete.json";
  std::ofstream(incomplete) << "{\"agent\": 1}\n";
  const std::string m2 = error_of(incomplete);
  EXPECT_EQ(m2.rfind(incomplete.string() + ": ", 0), 0u) << m2;
  const fs::path bad_hex = dir / "bad-hex.json";
  nlohmann::json j = sample_results();
  j["runs"][0]["theta_hex_per_epoch"][0][0] = "not-hex";
  std::ofstream(bad_hex) << j.dump();
  const std::string m3 = error_of(bad_hex);
  EXPECT_EQ(m3.rfind(bad_hex.string() + ": ", 0), 0u) << m3;
  // Writing where the folder cannot be created names it.
  const fs::path blocker = dir / "file";
  std::ofstream(blocker) << "x";
  try {
    report::write_agent_results(blocker / "agent-0.json", sample_results());
    ADD_FAILURE() << "wrote below a regular file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(blocker.string()), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

// ---- the results journal ----------------------------------------------------------------------

std::vector<report::AgentRunResult> empty_runs(std::size_t n) { return std::vector<report::AgentRunResult>(n); }

std::vector<double> theta_for(std::uint32_t run, std::uint32_t index) {
  return {static_cast<double>(run) + 0.25, -static_cast<double>(index), index % 2 == 0 ? kDenorm : -0.0};
}

/// A journal at `file` with `per_run[r]` records of run r; returns the chain after each record.
std::vector<std::uint64_t> write_journal(const fs::path& file, const std::vector<std::uint32_t>& per_run) {
  agent::ResultsJournal j(file);
  j.reset();
  std::vector<std::uint64_t> chains;
  for (std::uint32_t r = 0; r < per_run.size(); ++r)
    for (std::uint32_t i = 0; i < per_run[r]; ++i) {
      j.append(r, i, theta_for(r, i));
      chains.push_back(j.chain());
    }
  j.flush();
  j.sync();
  return chains;
}

std::string journal_error(const fs::path& file, std::uint64_t count, std::uint64_t chain, std::size_t runs = 2) {
  agent::ResultsJournal j(file);
  auto rs = empty_runs(runs);
  try {
    j.replay(count, chain, rs);
  } catch (const core::StateError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("not a StateError: ") + e.what();
  }
  return "";
}

TEST(DriverJournal, ReplaysEveryRunsThetasBitForBitAndCutsWhatFollows) {
  const fs::path dir = temp_dir("journal-replay");
  fs::create_directories(dir);
  const fs::path file = dir / "results.journal";
  const auto chains = write_journal(file, {3, 2});
  ASSERT_EQ(chains.size(), 5u);
  {
    agent::ResultsJournal j(file);
    auto rs = empty_runs(2);
    j.replay(5, chains[4], rs);
    ASSERT_EQ(rs[0].theta_per_epoch.size(), 3u);
    ASSERT_EQ(rs[1].theta_per_epoch.size(), 2u);
    for (std::uint32_t r = 0; r < 2; ++r)
      for (std::uint32_t i = 0; i < rs[r].theta_per_epoch.size(); ++i)
        EXPECT_TRUE(same_bits(rs[r].theta_per_epoch[i], theta_for(r, i))) << r << "," << i;
    EXPECT_EQ(j.records(), 5u);
    EXPECT_EQ(j.chain(), chains[4]);
  }
  const auto full = fs::file_size(file);
  {
    // A checkpoint older than the journal's end: the records after it are cut, and the agent
    // appends its recomputed ones from there.
    agent::ResultsJournal j(file);
    auto rs = empty_runs(2);
    j.replay(2, chains[1], rs);
    EXPECT_EQ(rs[0].theta_per_epoch.size(), 2u);
    EXPECT_TRUE(rs[1].theta_per_epoch.empty());
    EXPECT_LT(fs::file_size(file), full);
    j.append(0, 2, theta_for(0, 2));
    j.append(1, 0, theta_for(1, 0));
    j.append(1, 1, theta_for(1, 1));
    EXPECT_EQ(j.chain(), chains[4]);  // the same records give the same chain
    j.sync();
  }
  EXPECT_EQ(fs::file_size(file), full);
  EXPECT_EQ(journal_error(file, 5, chains[4]), "");
  // Zero records of a fresh session: nothing to read, everything cut.
  EXPECT_EQ(journal_error(file, 0, 0), "");
  EXPECT_EQ(fs::file_size(file), 16u);
  fs::remove_all(dir);
}

TEST(DriverJournal, AppendedRecordsReachTheFileAtFlushOrOnceTheyFillTheBuffer) {
  const fs::path dir = temp_dir("journal-flush");
  fs::create_directories(dir);
  const fs::path file = dir / "results.journal";
  const std::uintmax_t header = 16, record = 16 + 3 * 8 + 8;  // theta_for: 3 values
  std::uint64_t chain = 0;
  {
    agent::ResultsJournal j(file);
    j.reset();
    for (std::uint32_t i = 0; i < 3; ++i) j.append(0, i, theta_for(0, i));
    EXPECT_EQ(j.records(), 3u);
    EXPECT_EQ(j.unwritten(), 3u);
    EXPECT_EQ(fs::file_size(file), header);  // nothing written per record
    j.flush();
    EXPECT_EQ(j.unwritten(), 0u);
    EXPECT_EQ(fs::file_size(file), header + 3 * record);
    chain = j.chain();
    EXPECT_EQ(journal_error(file, 3, chain, 1), "");  // what a checkpoint built now would name
    // Past the buffer's bound, append() writes by itself: memory stays bounded.
    std::uint32_t i = 3;
    while (fs::file_size(file) == header + 3 * record && i < 100000) {
      j.append(0, i, theta_for(0, i));
      ++i;
    }
    EXPECT_EQ(fs::file_size(file), header + i * record);
    EXPECT_EQ(j.unwritten(), 0u);
    EXPECT_EQ((i - 3) * record, (agent::ResultsJournal::kFlushBytes + record - 1) / record * record);
  }
  fs::remove_all(dir);
}

TEST(DriverJournal, DamageMissingRecordsAndForeignJournalsAreStateErrors) {
  const fs::path dir = temp_dir("journal-damage");
  fs::create_directories(dir);
  const fs::path file = dir / "results.journal";
  const auto chains = write_journal(file, {3, 2});
  const auto size = fs::file_size(file);
  auto read_all = [&] {
    std::ifstream in(file, std::ios::binary);
    return std::vector<char>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  auto write_all = [&](const std::vector<char>& b) {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(b.data(), static_cast<std::streamsize>(b.size()));
  };
  const std::vector<char> good = read_all();
  ASSERT_EQ(good.size(), size);
  // Every single flipped bit, anywhere in the file, is found (header or record).
  for (std::size_t at = 0; at < good.size(); ++at) {
    SCOPED_TRACE("byte " + std::to_string(at));
    std::vector<char> bad = good;
    bad[at] = static_cast<char>(bad[at] ^ 0x10);
    write_all(bad);
    const std::string m = journal_error(file, 5, chains[4]);
    EXPECT_FALSE(m.empty());
    EXPECT_EQ(m.rfind("not a StateError", 0), std::string::npos) << m;
    EXPECT_NE(m.find(file.string()), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    if (::testing::Test::HasFailure()) break;
  }
  // Cut anywhere inside the checkpoint's records: missing.
  for (std::size_t n : {std::size_t{0}, std::size_t{10}, std::size_t{16}, good.size() / 2, good.size() - 1}) {
    write_all(std::vector<char>(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(n)));
    const std::string m = journal_error(file, 5, chains[4]);
    EXPECT_FALSE(m.empty()) << n;
    EXPECT_EQ(m.rfind("not a StateError", 0), std::string::npos) << m;
  }
  write_all(good);
  // A checkpoint that names more records than there are, or another chain.
  EXPECT_NE(journal_error(file, 6, chains[4]).find("missing"), std::string::npos);
  EXPECT_NE(journal_error(file, 5, chains[3]).find("hash chain differs"), std::string::npos);
  // Another agent's journal (other thetas): the same count, another chain.
  {
    agent::ResultsJournal j(dir / "other.journal");
    j.reset();
    for (std::uint32_t i = 0; i < 5; ++i) j.append(i < 3 ? 0 : 1, i < 3 ? i : i - 3, {1.0, 2.0, 3.0});
  }
  EXPECT_NE(journal_error(dir / "other.journal", 5, chains[4]).find("hash chain differs"), std::string::npos);
  // Fewer runs configured than the journal holds: out of order, not an out-of-range access.
  EXPECT_NE(journal_error(file, 5, chains[4], 1).find("out of order"), std::string::npos);
  fs::remove_all(dir);
}

TEST(DriverJournal, AppendNeedsReplayOrResetAndResetRepairsABadHeader) {
  const fs::path dir = temp_dir("journal-header");
  fs::create_directories(dir);
  const fs::path file = dir / "results.journal";
  write_journal(file, {1});
  {
    agent::ResultsJournal j(file);  // an existing journal: its position is not known yet
    EXPECT_THROW(j.append(0, 1, {1.0}), std::logic_error);
  }
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out << "not a journal at all";
  }
  EXPECT_NE(journal_error(file, 0, 0).find("bad header"), std::string::npos);
  {
    agent::ResultsJournal j(file);
    j.reset();  // what --fresh does
    j.append(0, 0, {1.0});
    EXPECT_EQ(j.records(), 1u);
  }
  fs::remove_all(dir);
}

TEST(DriverJournal, CheckpointSizeDoesNotGrowWithEpochsAndTheJournalReplaysTheResults) {
  // A real session: the recorder appends every epoch's theta to the journal; the checkpoint
  // holds only counts. 4 and 40 epochs must give checkpoints of about the same size, and the
  // journal must give back exactly what the recorder holds.
  std::vector<std::size_t> sizes;
  for (std::int64_t epochs : {4, 40}) {
    SCOPED_TRACE(std::to_string(epochs) + " epochs");
    const config::Config cfg = two_agent_config(epochs);
    const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net);
    const fs::path dir = temp_dir("journal-size-" + std::to_string(epochs));
    fs::create_directories(dir);
    agent::ResultsJournal journal(dir / "results.journal");
    journal.reset();
    agent::ResultsRecorder recorder(s.runs);
    recorder.set_journal(&journal);
    rs[0]->add_observer(recorder);
    ASSERT_TRUE(drive(rs));
    agent::AgentCheckpoint c;
    c.runs = recorder.summary(&c.recorded);
    journal.flush();  // as the agent's checkpoint_of(): a checkpoint names written records
    c.journal_records = journal.records();
    c.journal_chain = journal.chain();
    ASSERT_EQ(c.recorded, (std::vector<std::uint64_t>{static_cast<std::uint64_t>(epochs) + 1,
                                                      static_cast<std::uint64_t>(epochs) + 1}));
    sizes.push_back(agent::encode(c).size());
    journal.sync();

    const agent::AgentCheckpoint d = agent::decode_checkpoint(agent::encode(c));
    agent::ResultsJournal reopened(dir / "results.journal");
    auto runs = d.runs;
    reopened.replay(d.journal_records, d.journal_chain, runs);
    const auto expected = recorder.snapshot();
    ASSERT_EQ(runs.size(), expected.size());
    for (std::size_t r = 0; r < runs.size(); ++r) {
      ASSERT_EQ(runs[r].theta_per_epoch.size(), expected[r].theta_per_epoch.size());
      for (std::size_t e = 0; e < runs[r].theta_per_epoch.size(); ++e)
        EXPECT_TRUE(same_bits(runs[r].theta_per_epoch[e], expected[r].theta_per_epoch[e])) << r << "," << e;
    }
    fs::remove_all(dir);
  }
  // CBOR integers grow by a byte or two; the thetas (36 more per run) do not enter.
  EXPECT_LE(sizes[1], sizes[0] + 16) << sizes[0] << " vs " << sizes[1];
}

TEST(DriverStatus, EpochEndStatusesAreThrottledButStateChangesAndEachRunsLastEpochAreNot) {
  // Period 0: every epoch end publishes. A period longer than the session: only the state
  // changes (start, each run's start, finish) and each run's last epoch. Counted, not timed.
  constexpr std::int64_t kEpochs = 6;
  const config::Config cfg = two_agent_config(kEpochs);
  for (const bool throttled : {false, true}) {
    SCOPED_TRACE(throttled ? "throttled" : "every epoch");
    const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
    TestNetwork net(s.sc.net.graph, s.schedule);
    auto rs = s.runners(net);
    std::vector<std::pair<std::string, std::int64_t>> sent;  // state, epoch
    agent::StatusReporter reporter(
        [&](const std::string& state, const core::AgentRunner* r) { sent.emplace_back(state, r->tag().epoch); },
        throttled ? std::chrono::steady_clock::duration(std::chrono::hours(1)) : std::chrono::steady_clock::duration(0));
    rs[0]->add_observer(reporter);
    ASSERT_TRUE(drive(rs));
    const std::size_t runs = 2, per_run_epochs = throttled ? 1 : kEpochs;
    EXPECT_EQ(sent.size(), 1 + runs * (1 + per_run_epochs) + 1);
    ASSERT_FALSE(sent.empty());
    EXPECT_EQ(sent.back().first, "finished");
    int last_epochs = 0;
    for (const auto& [state, epoch] : sent) last_epochs += state == "running" && epoch == kEpochs ? 1 : 0;
    EXPECT_EQ(last_epochs, 2) << "each run's last epoch end is always sent";
  }
}

TEST(DriverJournal, TheSessionsLastCheckpointIsDurableBeforeTheEndBarrier) {
  // Neighbours may leave as soon as this agent announces FINISHED; if it died then with its last
  // checkpoint still in flight, its restart would need vectors nobody serves any more.
  const config::Config cfg = two_agent_config(3);
  const Session s(cfg, {run_named(cfg, "fast_diffusion"), run_named(cfg, "gtd2")});
  core::AgentRunner::Options opt;
  opt.checkpoint_every_epochs = 1;
  TestNetwork net(s.sc.net.graph, s.schedule);
  auto rs = s.runners(net, opt);
  const fs::path dir = temp_dir("last-checkpoint");
  {
    agent::AgentState state(dir);
    state.journal().reset();
    agent::CheckpointWriter writer(state);
    std::uint64_t submitted = 0;
    agent::Checkpointer checkpointer(writer, [&](const core::AgentRunner& r) {
      ++submitted;
      agent::AgentCheckpoint c;
      c.position = r.position();
      return c;
    });
    struct AtTheEnd : core::RunnerObserver {
      agent::CheckpointWriter* writer = nullptr;
      const std::uint64_t* submitted = nullptr;
      std::vector<std::pair<std::uint64_t, std::uint64_t>> seen;  // (written, submitted) at the last one
      void on_checkpoint_due(const core::AgentRunner& r) override {
        if (r.run_index() >= r.schedule().runs) seen.emplace_back(writer->written(), *submitted);
      }
    } at_end;
    at_end.writer = &writer;
    at_end.submitted = &submitted;
    rs[0]->add_observer(checkpointer);
    rs[0]->add_observer(at_end);
    ASSERT_TRUE(drive(rs));
    ASSERT_EQ(at_end.seen.size(), 1u);
    EXPECT_EQ(at_end.seen[0].first, at_end.seen[0].second) << "written / submitted when the last checkpoint was due";
    EXPECT_EQ(submitted, 2u * 3u);  // every epoch (a run's last epoch end is its run end)
  }
  fs::remove_all(dir);
}

}  // namespace

// The data generator's references, kept in the state directory: read back with the same bits by
// a later process of the same configuration and run, ignored for another one, and gone after
// --fresh (discard).
TEST(AgentStateReferences, KeptForTheSameConfigAndRunOnly) {
  const fs::path dir = temp_dir("references");
  const agent::References r{{0.1, -2.5e-300, 3.0}, {std::nextafter(1.0, 2.0), 0.0, -7.25}};
  {
    agent::AgentState state(dir);
    EXPECT_FALSE(state.load_references(42, "run").has_value());
    state.save_references(42, "run", r);
  }
  agent::AgentState again(dir);
  const auto got = again.load_references(42, "run");
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->theta_o, r.theta_o);  // exact: the same doubles
  EXPECT_EQ(got->theta_emp, r.theta_emp);
  EXPECT_FALSE(again.load_references(43, "run").has_value());
  EXPECT_FALSE(again.load_references(42, "other").has_value());
  again.discard();
  EXPECT_FALSE(again.load_references(42, "run").has_value());
  fs::remove_all(dir);
}
