// The rejoin protocol under injected faults, in one process and in injected time: K real agents
// (AgentRunner + the config's algorithms) over net::MemoryNetwork, stepped on one thread. The
// clock moves only when nobody can, to the next deadline, so every timeout is exact and every
// run deterministic. Each completed run is compared bit for bit with the lockstep simulator.
#include <gtest/gtest.h>
#include <unistd.h>
#include <fstream>
#include <filesystem>

#include <cstring>
#include <limits>
#include <functional>
#include <memory>
#include <optional>

#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/net/memory_network.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"
#include "../support/exchange_state.hpp"

using namespace fdpe;

namespace {

/// A saved exchange state made larger and wrong everywhere: what save(State&) must overwrite.
void poison(net::PeerProtocol::State& s) {
  s.sent_first = -7;
  for (auto& v : s.sent) v.push_back(1e300);
  s.sent.push_back({1e300, -1e300});
  for (auto& l : s.received) {
    l.agent = -3;
    l.first = -5;
    for (auto& v : l.rounds) v.push_back(1e300);
    l.rounds.push_back({});
    l.rounds.push_back({2e300});
  }
  net::PeerProtocol::State::Lane extra;
  extra.agent = 999;
  extra.rounds = {{3e300}, {}};
  s.received.push_back(extra);
}


const std::string kConfigDir = FDPE_CONFIG_DIR;
constexpr double kLease = 2.0;
constexpr double kRejoin = 10.0;
constexpr double kSilence = 5.0;

config::Config small_config(int epochs, bool all_runs = false) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = epochs;
  if (!all_runs) cfg.algorithm.runs.resize(1);  // fast_diffusion
  return cfg;
}

/// What a checkpoint of one agent holds in memory: the runner's position and the exchange state.
struct Saved {
  core::RunnerPosition position;
  net::PeerProtocol::State exchange;
  bool valid = false;
  Eigen::VectorXd final_theta;  ///< at the last run's end (what the agent's results file keeps)
};

/// K agents of a config over a MemoryNetwork, with their latest checkpoints.
class Swarm {
 public:
  /// lockstep: the lockstep combine protocol (ProtocolOptions::lockstep): own vectors re-sent on
  /// the adaptive timer. seed: for the faults' probabilities. checkpoint_max_rounds: checkpoints
  /// at most this many rounds apart (AgentRunner::Options; 0 = every epoch end only).
  /// retention: the rounds neighbours keep (0 = what the checkpoint interval needs).
  explicit Swarm(config::Config cfg, bool lockstep = false, std::uint64_t seed = 1, std::int64_t checkpoint_max_rounds = 0,
                 std::int64_t retention = 0)
      : lockstep_(lockstep),
        seed_(seed),
        max_rounds_(checkpoint_max_rounds),
        retention_(retention),
        cfg_(std::move(cfg)),
        sc_(problem::build_scenario(cfg_)),
        net_(make_network()) {
    const int K = sc_.K();
    runners_.resize(static_cast<std::size_t>(K));
    savers_.resize(static_cast<std::size_t>(K));
    saved_.resize(static_cast<std::size_t>(K));
    history_.resize(static_cast<std::size_t>(K));
    alive_.assign(static_cast<std::size_t>(K), true);
    left_.assign(static_cast<std::size_t>(K), false);
    for (int k = 0; k < K; ++k) start(k, nullptr);
  }

  int K() const { return sc_.K(); }
  /// false: finished agents stay (their endpoints do not leave), so barriers rely on hellos alone.
  void set_leave_when_done(bool v) { leave_when_done_ = v; }
  net::MemoryNetwork& net() { return net_; }
  core::AgentRunner& runner(int k) { return *runners_[static_cast<std::size_t>(k)]; }
  const Saved& saved(int k) const { return saved_[static_cast<std::size_t>(k)]; }
  /// The positions that restarts resumed from, in order.
  const std::vector<core::RunnerPosition>& resumed_from() const { return resumed_from_; }
  core::RoundSchedule schedule() const {
    return {static_cast<std::uint32_t>(cfg_.algorithm.runs.size()), cfg_.algorithm.epochs, sc_.J()};
  }
  /// Agent k's round, numbered as it knows the schedule (the runs it saw stop early included).
  std::int64_t round_of(int k) {
    const auto& t = runner(k).tag();
    const core::RoundSchedule& sch = runner(k).schedule();
    return t.run >= sch.runs ? sch.rounds() : sch.index(t);
  }
  /// Every checkpoint agent k wrote, oldest first.
  const std::vector<Saved>& history(int k) const { return history_[static_cast<std::size_t>(k)]; }
  /// Agent k started again from an older checkpoint than its last (fdpe-agent's writer thread
  /// can leave the newest one unwritten).
  void restart_from(int k, const Saved& s) {
    resumed_from_.push_back(s.position);
    start(k, &s);
    alive_[static_cast<std::size_t>(k)] = true;
  }

  /// SIGKILL of agent k: its runner is gone, its neighbours see it lost after the lease.
  void kill(int k) {
    net_.kill(k);
    alive_[static_cast<std::size_t>(k)] = false;
  }
  /// The same agent started again, from its last checkpoint (or from round 0 without one).
  void restart(int k, bool from_checkpoint = true) {
    const Saved& s = saved_[static_cast<std::size_t>(k)];
    if (from_checkpoint && s.valid) resumed_from_.push_back(s.position);
    start(k, from_checkpoint && s.valid ? &s : nullptr);
    alive_[static_cast<std::size_t>(k)] = true;
  }

  /// Steps every live, unfrozen agent until all are done or `stop_when()` holds (checked after
  /// each pass). When nobody can move, the clock jumps to the next event. Returns false when
  /// nothing is left to happen although agents are not done (a hang).
  bool drive(const std::function<bool()>& stop_when = nullptr, int max_passes = 10000000) {
    for (int pass = 0; pass < max_passes; ++pass) {
      bool progress = false, running = false;
      for (int k = 0; k < K(); ++k) {
        const auto i = static_cast<std::size_t>(k);
        if (!alive_[i] || left_[i] || net_.frozen(k)) {
          running = running || (alive_[i] && !left_[i]);
          continue;
        }
        auto& r = *runners_[i];
        if (r.phase() == core::RunnerPhase::kDone) {
          // The process exits: with everything done, or having failed (unless the test keeps the
          // processes around, to check that the barriers need no departures).
          if (!leave_when_done_) continue;
          net_.leave(k);
          left_[i] = true;
          progress = true;
          continue;
        }
        running = true;
        r.step();
        progress = progress || !r.pending();
      }
      if (!running) return true;
      if (!leave_when_done_) {
        bool all_done = true;
        for (const auto& r : runners_) all_done = all_done && r->phase() == core::RunnerPhase::kDone;
        if (all_done) return true;
      }
      if (stop_when && stop_when()) return true;
      if (!progress) {
        const auto t = net_.next_event();
        if (t == net::TimePoint::max()) return false;
        net_.clock().advance_to(t);
      }
    }
    return false;
  }

  /// Final theta of every agent equals the lockstep simulator's, bit for bit, for every run.
  void expect_bit_identical_to_simulator() {
    // The stopping rule: every agent ended every run where the simulator's run stopped.
    if (cfg_.algorithm.tolerance > 0)
      for (std::size_t r = 0; r < cfg_.algorithm.runs.size(); ++r) {
        const auto ref = sim::run_simulation(sc_, cfg_, cfg_.algorithm.runs[r], static_cast<std::uint32_t>(r));
        const std::int64_t epochs = ref.stopped_epoch >= 0 ? ref.stopped_epoch : cfg_.algorithm.epochs;
        for (int k = 0; k < K(); ++k)
          EXPECT_EQ(runner(k).schedule().epochs_of(static_cast<std::uint32_t>(r)), epochs) << "agent " << k << " run " << r;
      }
    // The simulator runs one run at a time; the swarm ran them in sequence: compare the last run.
    const auto& last = cfg_.algorithm.runs.back();
    const auto ref = sim::run_simulation(sc_, cfg_, last, static_cast<std::uint32_t>(cfg_.algorithm.runs.size() - 1));
    ASSERT_FALSE(ref.diverged);
    for (int k = 0; k < K(); ++k) {
      ASSERT_EQ(runner(k).outcome(), core::RunnerOutcome::kCompleted) << "agent " << k;
      // An agent restarted with every round done has no algorithm: its result is the saved one.
      const Eigen::VectorXd th = runner(k).algorithm() ? Eigen::VectorXd(runner(k).algorithm()->theta())
                                                       : saved_[static_cast<std::size_t>(k)].final_theta;
      const Eigen::VectorXd& want = ref.final_theta[static_cast<std::size_t>(k)];
      ASSERT_EQ(th.size(), want.size());
      for (Eigen::Index m = 0; m < th.size(); ++m)
        EXPECT_EQ(std::memcmp(&th(m), &want(m), sizeof(double)), 0) << "agent " << k << " theta_" << m;
    }
  }

  /// A counter summed over every agent's latest endpoint.
  std::uint64_t total(std::uint64_t net::ProtocolCounters::*field) {
    std::uint64_t n = 0;
    for (int k = 0; k < K(); ++k) n += net_.protocol(k).counters().*field;
    return n;
  }

 private:
  class Saver final : public core::RunnerObserver {
   public:
    Saver(Swarm& s, int k) : s_(s), k_(k) {}
    void on_checkpoint_due(const core::AgentRunner& r) override {
      Saved& out = s_.saved_[static_cast<std::size_t>(k_)];
      out.position = r.position();
      // Into the previous checkpoint's state, as the agent saves (its vectors reused): it must
      // end as a fresh save(), whatever it held; the restarts restore from it. Made larger and
      // wrong first (a lane too many, a round too many, longer vectors, a kept round where none
      // is), so that every checkpoint also tries the shrinking paths.
      const net::PeerProtocol::State fresh = s_.net_.protocol(k_).save();
      poison(out.exchange);
      s_.net_.protocol(k_).save(out.exchange);
      EXPECT_TRUE(test::same_exchange_state(out.exchange, fresh)) << "agent " << k_ << ": save(into) differs from save()";
      out.valid = true;
      if (s_.keep_history_) s_.history_[static_cast<std::size_t>(k_)].push_back(out);
    }
    void on_run_end(const core::AgentRunner& r) override {
      if (r.run_index() + 1 == r.schedule().runs) s_.saved_[static_cast<std::size_t>(k_)].final_theta = r.algorithm()->theta();
    }

   private:
    Swarm& s_;
    int k_;
  };

  net::MemoryNetwork make_network() {
    net::MemoryNetwork::Options o;
    o.protocol.start_timeout_s = 20;
    o.protocol.silence_timeout_s = kSilence;
    o.protocol.rejoin_timeout_s = kRejoin;
    o.protocol.end_timeout_s = 10;
    o.protocol.log_interval_s = 1e6;  // keep the test output small
    o.protocol.hello_interval_s = 0.25;
    o.protocol.resend_after_s = 0.5;
    // The saves are synchronous here: a restart is at most one interval back (fdpe-agent's
    // writer thread makes that two, and keeps three).
    o.protocol.retention = retention_ > 0 ? retention_ : 2 * core::checkpoint_interval_rounds(1, sc_.J(), max_rounds_) + 2;
    o.liveliness_lease_s = kLease;
    o.run_id = "faults";
    o.fingerprint = 7;
    o.protocol.lockstep = lockstep_;
    o.protocol.retransmit_max_s = o.protocol.resend_after_s;
    o.seed = seed_;
    // Under the stopping rule the vectors carry the vote's entries too.
    const int dim = 2 * static_cast<int>(sc_.problem.theta_prior.size()) + (cfg_.algorithm.tolerance > 0 ? core::kVoteEntries : 0);
    return net::MemoryNetwork(sc_.net.graph, dim, schedule(), o);
  }

  void start(int k, const Saved* from) {
    const auto i = static_cast<std::size_t>(k);
    core::NeighbourExchange& ex = net_.connect(k, from ? &from->exchange : nullptr);
    core::AgentRunner::Options ro;
    ro.checkpoint_every_epochs = 1;
    ro.checkpoint_max_rounds = max_rounds_;
    ro.refuse_non_finite = true;
    ro.tolerance = cfg_.algorithm.tolerance;
    ro.vote_rounds = cfg_.algorithm.tolerance > 0 ? sc_.net.graph.diameter() : 0;
    runners_[i] = std::make_unique<core::AgentRunner>(
        k, schedule(), problem::algorithm_factory(cfg_, cfg_.algorithm.runs, k, sc_.agents[i].data, sc_.problem, sc_.net),
        ex, ro);
    savers_[i] = std::make_unique<Saver>(*this, k);
    runners_[i]->add_observer(*savers_[i]);
    if (from) runners_[i]->resume(from->position);
    left_[i] = false;
  }

  bool lockstep_;
  std::uint64_t seed_;
  std::int64_t max_rounds_;
  std::int64_t retention_;
  config::Config cfg_;
  problem::Scenario sc_;
  net::MemoryNetwork net_;
  std::vector<std::unique_ptr<core::AgentRunner>> runners_;
  std::vector<std::unique_ptr<Saver>> savers_;
  std::vector<Saved> saved_;
  std::vector<std::vector<Saved>> history_;
  std::vector<core::RunnerPosition> resumed_from_;
  std::vector<bool> alive_, left_;
  bool leave_when_done_ = true;

 public:
  bool keep_history_ = false;  ///< history(k) records every checkpoint (memory: tests that need it)
};

class Faults : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { runtime::init_logging("test_faults", -1, "error"); }
};

}  // namespace

TEST_F(Faults, APerfectNetworkNeedsNoRepairAndGivesTheSimulatorsBits) {
  Swarm s(small_config(6, true));
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_EQ(s.total(&net::ProtocolCounters::resend_requests), 0u);
  EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
}

TEST_F(Faults, TheEndBarrierCompletesOnHellosAloneWhenNobodyLeaves) {
  Swarm s(small_config(3));
  s.set_leave_when_done(false);
  // Also lose some of the finish announcements: re-announcements must make up for them.
  s.net().add_fault({net::Fault::Action::kDrop, -1, -1, net::MessageKind::kHello, -1, 15});
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
}

/// Three SIGKILLs of random agents at random rounds (inside a round or between two), each down
/// for a random time before or after the lease lapses, then restarted from its checkpoint.
void kill_three_times_at_random(Swarm& s, core::Rng& rng) {
  const std::int64_t total = s.schedule().rounds();
  for (int kill = 0; kill < 3; ++kill) {
    const int victim = static_cast<int>(rng.below(static_cast<std::uint64_t>(s.K())));
    const std::int64_t at = static_cast<std::int64_t>(rng.below(static_cast<std::uint64_t>(total)));
    const bool mid_round = rng.below(2) == 1;
    const double down_s = 0.1 + 6.0 * rng.uniform01();  // before or after the lease lapses
    ASSERT_TRUE(s.drive([&] {
      return s.round_of(victim) >= at &&
             (!mid_round || s.runner(victim).phase() == core::RunnerPhase::kReceive ||
              s.runner(victim).phase() == core::RunnerPhase::kDone);
    }));
    if (s.runner(victim).phase() == core::RunnerPhase::kDone) continue;
    s.kill(victim);
    const auto t = s.net().clock().now() + std::chrono::duration_cast<net::Clock::duration>(std::chrono::duration<double>(down_s));
    ASSERT_TRUE(s.drive([&] { return s.net().clock().now() >= t; }));
    s.restart(victim);
  }
}

TEST_F(Faults, RandomKillsAtRandomMomentsAlwaysEndWithTheSimulatorsBits) {
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    SCOPED_TRACE(seed);
    core::Rng rng(seed);
    Swarm s(small_config(5, seed % 3 == 0));
    ASSERT_NO_FATAL_FAILURE(kill_three_times_at_random(s, rng));
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
  }
}

TEST_F(Faults, CheckpointsInsideEpochsBoundTheReplaysAndKeepTheBits) {
  // Checkpoints every 7 rounds of 30-round epochs: restarts resume between two rounds of an
  // epoch, and the neighbours keep only 2 x 7 + 2 rounds for them (not 2 epochs' worth).
  int inside_epochs = 0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    SCOPED_TRACE(seed);
    core::Rng rng(seed + 100);
    Swarm s(small_config(4, seed % 4 == 0), seed % 2 == 0, seed, 7);
    ASSERT_NO_FATAL_FAILURE(kill_three_times_at_random(s, rng));
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
    // Every restart resumed at a multiple of 7 rounds of its run (or at a run's start).
    for (const core::RunnerPosition& p : s.resumed_from()) {
      if (p.algorithm.empty()) continue;
      const auto [epoch, iteration] = core::AgentAlgorithm::saved_round(p.algorithm);
      EXPECT_EQ((epoch * s.schedule().iterations + iteration) % 7, 0) << epoch << "/" << iteration;
      inside_epochs += iteration != 0 ? 1 : 0;
    }
  }
  EXPECT_GE(inside_epochs, 8) << "restarts between two rounds of an epoch";
}

TEST_F(Faults, DroppedVectorsAreReRequestedAndRepaired) {
  Swarm s(small_config(6));
  for (int r : {3, 31, 95, 96, 97}) s.net().add_fault({net::Fault::Action::kDrop, 1, -1, net::MessageKind::kVector, r});
  s.net().add_fault({net::Fault::Action::kDrop, -1, 4, net::MessageKind::kVector, 50, 3});
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_GE(s.net().stats().dropped, 6u);
  EXPECT_GE(s.total(&net::ProtocolCounters::resend_requests), 6u);
  EXPECT_GE(s.total(&net::ProtocolCounters::replayed), 6u);
}

TEST_F(Faults, DuplicatesAreDroppedAndCounted) {
  Swarm s(small_config(4));
  s.net().add_fault({net::Fault::Action::kDuplicate, -1, -1, net::MessageKind::kVector, -1, 200});
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_EQ(s.net().stats().duplicated, 200u);
  EXPECT_EQ(s.total(&net::ProtocolCounters::duplicates), 200u);
}

TEST_F(Faults, DelayedAndReorderedVectorsArriveLateAndAreCheckedAsReplays) {
  Swarm s(small_config(4));
  // Held until the receiver has collected two rounds later: the receiver re-requests the round,
  // goes on, and the held copy then arrives late: a duplicate, checked bit for bit.
  net::Fault f{net::Fault::Action::kHold, 2, -1, net::MessageKind::kVector, 40, 100};
  f.release_after_round = 42;
  s.net().add_fault(f);
  net::Fault g{net::Fault::Action::kHold, 5, -1, net::MessageKind::kHello, -1, 3};
  g.release_after_s = 3.0;  // the first hellos reordered behind later ones
  s.net().add_fault(g);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_GE(s.net().stats().held, 2u);
  EXPECT_GE(s.total(&net::ProtocolCounters::duplicates), 1u);
  EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
}

TEST_F(Faults, AKilledAgentRestartedFromItsCheckpointRejoinsWithTheSameBits) {
  Swarm s(small_config(8, true));
  const std::int64_t J = s.schedule().iterations;
  // Kill agent 3 in the middle of run 1's third epoch, between its send and its receive.
  ASSERT_TRUE(s.drive([&] { return s.round_of(3) == s.schedule().rounds_per_run() + 2 * J + 17 &&
                                   s.runner(3).phase() == core::RunnerPhase::kReceive; }));
  ASSERT_TRUE(s.saved(3).valid);
  s.kill(3);
  // Its neighbours wait: nothing completes while it is down.
  const auto killed_at = s.net().clock().now();
  ASSERT_TRUE(s.drive([&] { return s.net().clock().now() > killed_at + std::chrono::seconds(4); }));
  s.restart(3);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_GE(s.total(&net::ProtocolCounters::rejoins), 1u);
  EXPECT_GE(s.total(&net::ProtocolCounters::duplicates), 1u) << "the replayed rounds reach the neighbours again";
  EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
}

TEST_F(Faults, TwoNeighboursKilledTogetherBothRejoin) {
  Swarm s(small_config(6));
  ASSERT_TRUE(s.drive([&] { return s.round_of(0) >= 100; }));
  const auto& neighbours = s.net().protocol(0).neighbours();
  ASSERT_FALSE(neighbours.empty());
  const int other = neighbours.front();
  s.kill(0);
  s.kill(other);
  s.restart(other);
  s.restart(0);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
}

TEST_F(Faults, AKillDuringTheEndBarrierRestartsAsFinished) {
  Swarm s(small_config(3));
  // Agent 6 has computed everything (its final checkpoint is written) and waits for its neighbours.
  ASSERT_TRUE(s.drive([&] { return s.runner(6).phase() == core::RunnerPhase::kFinishing; }));
  ASSERT_EQ(s.saved(6).position.run, s.schedule().runs);
  s.kill(6);
  s.restart(6);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
}

TEST_F(Faults, ANeighbourThatNeverComesBackFailsEveryAgentWithinTheRejoinTimeoutNamingIt) {
  Swarm s(small_config(6));
  ASSERT_TRUE(s.drive([&] { return s.round_of(2) >= 70; }));
  s.kill(2);
  const auto killed_at = s.net().clock().now();
  ASSERT_TRUE(s.drive());
  const double waited = std::chrono::duration<double>(s.net().clock().now() - killed_at).count();
  EXPECT_LE(waited, kLease + kRejoin + 1.0);
  EXPECT_GE(waited, kLease + kRejoin - 1e-6);  // not earlier than the rejoin timeout allows
  for (int k = 0; k < s.K(); ++k) {
    if (k == 2) continue;
    EXPECT_EQ(s.runner(k).outcome(), core::RunnerOutcome::kPeerLost) << "agent " << k;
    EXPECT_EQ(s.net().protocol(k).lost_agent(), 2) << "agent " << k << " names the lost agent";
  }
}

TEST_F(Faults, AFreezeShorterThanTheLeaseIsNothingAndALongerOneIsARecoveredLoss) {
  for (const double freeze : {1.0, 6.0}) {
    SCOPED_TRACE(freeze);
    Swarm s(small_config(4));
    ASSERT_TRUE(s.drive([&] { return s.round_of(5) >= 45; }));
    s.net().freeze(5, freeze);  // SIGSTOP, then SIGCONT
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_EQ(s.total(&net::ProtocolCounters::rejoins), 0u);  // the same incarnation came back
  }
}

TEST_F(Faults, ALivelinessLapseThatNeverRecoversWhileMessagesArriveIsNotALoss) {
  // Fast DDS's liveliness of agent 5 lapses as one neighbour sees it and never comes back,
  // while 5 runs on and its vectors arrive. Time passes as the rounds go (half a second per
  // round, so the session outlasts the rejoin timeout several times over): the neighbour must
  // not give 5 up, since it keeps hearing from it.
  for (const bool lockstep : {false, true}) {
    SCOPED_TRACE(lockstep ? "lockstep" : "reliable");
    Swarm s(small_config(3), lockstep);
    const int observer = s.net().protocol(5).neighbours().front();
    ASSERT_TRUE(s.drive([&] { return s.round_of(observer) >= 5; }));
    s.net().lose_liveliness(observer, 5);
    const std::int64_t rounds = s.schedule().rounds();
    for (std::int64_t r = 6; r <= rounds; ++r) {
      ASSERT_TRUE(s.drive([&] { return s.round_of(observer) >= r; })) << r;
      s.net().clock().advance_to(s.net().clock().now() + std::chrono::milliseconds(500));
    }
    ASSERT_GT(0.5 * static_cast<double>(rounds - 6), 3 * kRejoin);
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
  }
}

TEST_F(Faults, AHungNeighbourIsReportedAfterTheSilenceTimeout) {
  Swarm s(small_config(4));
  ASSERT_TRUE(s.drive([&] { return s.round_of(7) >= 30; }));
  // Agent 7's process lives (its liveliness never lapses) but its thread does nothing: its
  // neighbours hear nothing from it, not even keepalives.
  s.net().hang(7);
  const auto at = s.net().clock().now();
  s.drive([&] {
    for (int n : s.net().protocol(7).neighbours())
      if (s.runner(n).phase() != core::RunnerPhase::kDone) return false;
    return true;
  });
  const double waited = std::chrono::duration<double>(s.net().clock().now() - at).count();
  EXPECT_LE(waited, kSilence + 1.0);
  for (int n : s.net().protocol(7).neighbours()) EXPECT_EQ(s.runner(n).outcome(), core::RunnerOutcome::kTimeout);
}

TEST_F(Faults, AReplayThatDiffersFromWhatWasReceivedIsAnIntegrityError) {
  Swarm s(small_config(6));
  ASSERT_TRUE(s.drive([&] { return s.round_of(1) >= 80 && s.runner(1).phase() == core::RunnerPhase::kReceive; }));
  const std::int64_t checkpoint_round = 60;  // agent 1 resumes at the start of epoch 2
  ASSERT_EQ(s.saved(1).position.run, 0u);
  s.kill(1);
  // Its first recomputed vector reaches its neighbours with one bit flipped.
  s.net().add_fault({net::Fault::Action::kCorrupt, 1, -1, net::MessageKind::kVector, checkpoint_round + 3, 100});
  s.restart(1);
  s.drive();
  int integrity = 0;
  for (int n : s.net().protocol(1).neighbours()) {
    if (s.runner(n).outcome() != core::RunnerOutcome::kFailed) continue;
    EXPECT_EQ(s.net().protocol(n).failure(), net::PeerProtocol::Failure::kReplayMismatch);
    EXPECT_EQ(s.net().protocol(n).lost_agent(), 1);
    ++integrity;
  }
  EXPECT_EQ(integrity, static_cast<int>(s.net().protocol(1).neighbours().size()));
}

TEST_F(Faults, ADivergedAgentIsAbandonedAndItsNeighboursStopWaitingAtOnce) {
  auto cfg = small_config(20);
  cfg.algorithm.runs[0].steps.mu_theta = 1e150;
  cfg.algorithm.runs[0].steps.mu_omega = 1e150;
  Swarm s(cfg);
  const auto t0 = s.net().clock().now();
  ASSERT_TRUE(s.drive());
  int diverged = 0, lost = 0;
  for (int k = 0; k < s.K(); ++k) {
    diverged += s.runner(k).outcome() == core::RunnerOutcome::kDiverged;
    lost += s.runner(k).outcome() == core::RunnerOutcome::kPeerLost;
  }
  EXPECT_GE(diverged, 1);
  EXPECT_EQ(diverged + lost, s.K());
  // Failure spreads by announcement, long before any rejoin timeout.
  EXPECT_LT(std::chrono::duration<double>(s.net().clock().now() - t0).count(), kLease);
}

TEST_F(Faults, AnAgentRestartedWithoutItsCheckpointFarBehindItsNeighboursIsRefused) {
  Swarm s(small_config(10));
  ASSERT_TRUE(s.drive([&] { return s.round_of(4) >= 200; }));
  s.kill(4);
  s.restart(4, /*from_checkpoint=*/false);  // e.g. a wiped state directory: round 0
  s.drive([&] { return s.runner(4).phase() == core::RunnerPhase::kDone; });
  EXPECT_EQ(s.runner(4).outcome(), core::RunnerOutcome::kFailed);
  EXPECT_EQ(s.net().protocol(4).failure(), net::PeerProtocol::Failure::kOutOfReach);
}

namespace {

// A checkpoint's exchange state comes back from a file. restore() refuses rounds outside the
// schedule, before start() adds counts to them: a sent_first near 2^63 would overflow
// sent_first + sent.size() (found reading the code fuzz_checkpoint runs, docs/fuzzing.md).
// ---- the stopping rule (algorithm.tolerance) -------------------------------------------------

config::Config stopping_config() {
  // Two Fast Diffusion runs that the votes stop near epoch 190 of 1000.
  auto cfg = small_config(1000, true);
  cfg.algorithm.tolerance = 1e-3;
  cfg.algorithm.runs.resize(2);
  cfg.algorithm.runs[1] = cfg.algorithm.runs[0];
  cfg.algorithm.runs[1].name = "fd2";
  cfg.algorithm.runs[1].steps.mu_theta = 3e-7;
  return cfg;
}

TEST_F(Faults, TheStoppingRuleEndsEveryRunOfEveryAgentAtTheSimulatorsRoundWithItsBits) {
  Swarm s(stopping_config());
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  for (std::uint32_t r = 0; r < 2; ++r) {
    EXPECT_LT(s.runner(0).schedule().epochs_of(r), 1000) << "run " << r << " stopped early";
    EXPECT_GT(s.runner(0).schedule().epochs_of(r), 1);
  }
}

TEST_F(Faults, KillsDuringVotesResumeToTheSameStops) {
  // Checkpoints every 7 rounds: restarts resume inside votes (a vote takes the diameter's rounds
  // after every epoch end), also between the decision of a stop and the end of its epoch.
  const config::Config cfg = stopping_config();
  int in_vote = 0, resumed_in_vote = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    SCOPED_TRACE(seed);
    core::Rng rng(seed + 300);
    Swarm s(cfg, seed % 2 == 0, seed, 7);
    // Kill near the first run's stop, where the deciding votes are.
    const auto ref = sim::run_simulation(problem::build_scenario(cfg), cfg, cfg.algorithm.runs[0], 0);
    ASSERT_GE(ref.stopped_epoch, 3);
    const std::int64_t J = s.schedule().iterations;
    const auto votes = static_cast<std::uint64_t>(problem::build_network(cfg).graph.diameter());
    for (int kill = 0; kill < 3; ++kill) {
      const int victim = static_cast<int>(rng.below(static_cast<std::uint64_t>(s.K())));
      // Inside a vote (the first `diameter` rounds of an epoch) of one of the last three epochs.
      const std::int64_t at = (ref.stopped_epoch - 3 + static_cast<std::int64_t>(rng.below(3))) * J +
                              static_cast<std::int64_t>(rng.below(votes));
      ASSERT_TRUE(s.drive([&] { return s.round_of(victim) >= at || s.runner(victim).phase() == core::RunnerPhase::kDone; }));
      if (s.runner(victim).phase() == core::RunnerPhase::kDone) continue;
      in_vote += s.runner(victim).vote().in_flight ? 1 : 0;
      s.kill(victim);
      const auto t = s.net().clock().now() + std::chrono::duration_cast<net::Clock::duration>(std::chrono::duration<double>(3.0));
      ASSERT_TRUE(s.drive([&] { return s.net().clock().now() >= t; }));
      s.restart(victim);
    }
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
    for (const auto& p : s.resumed_from()) resumed_in_vote += p.vote.in_flight ? 1 : 0;
  }
  EXPECT_GE(in_vote, 6) << "kills while a vote was in flight";
  EXPECT_GE(resumed_in_vote, 1) << "restarts from a checkpoint taken inside a vote";
}

TEST_F(Faults, ARestartFromBeforeAStopCatchesUpWithNeighboursThatHaveNumberedRoundsPastIt) {
  // Agent 2 is killed in the second run, and restarted from a checkpoint taken before the first
  // run's stop was decided: it does not know the stop, its neighbours number their rounds past
  // it. It replays, decides the same stop at the same round, and goes on with their numbering.
  Swarm s(stopping_config(), false, 1, 7, 3 * 30 + 2);
  s.keep_history_ = true;
  const auto ref = sim::run_simulation(problem::build_scenario(stopping_config()), stopping_config(),
                                       stopping_config().algorithm.runs[0], 0);
  ASSERT_GE(ref.stopped_epoch, 2);
  const std::int64_t J = s.schedule().iterations, end0 = ref.stopped_epoch * J;
  ASSERT_TRUE(s.drive([&] { return s.round_of(2) >= end0 + 5; }));
  ASSERT_EQ(s.runner(2).tag().run, 1u);
  // Its newest checkpoint that predates the stop's decision (no run_epochs known yet).
  const Saved* before = nullptr;
  for (const Saved& sv : s.history(2))
    if (sv.position.run == 0 && sv.position.run_epochs.empty() && !sv.position.algorithm.empty()) before = &sv;
  ASSERT_NE(before, nullptr);
  const auto [epoch, iteration] = core::AgentAlgorithm::saved_round(before->position.algorithm);
  EXPECT_GE(epoch * J + iteration, end0 - 2 * J) << "recent enough for the neighbours' retention";
  s.kill(2);
  const auto t = s.net().clock().now() + std::chrono::seconds(3);
  ASSERT_TRUE(s.drive([&] { return s.net().clock().now() >= t; }));
  s.restart_from(2, *before);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
}

TEST(FaultsRestore, AnExchangeStateOutsideTheScheduleIsRefused) {
  struct NullTransport final : net::PeerTransport {
    void send(const net::PeerMessage&) override {}
  } transport;
  const core::RoundSchedule schedule{1, 10, 3};  // rounds 0..29
  net::PeerIdentity self;
  self.agent = 0;
  self.run_id = "restore";
  self.incarnation = net::make_incarnation(1, 1);
  // A fresh protocol each time (restore() only before start()); built outside the checks, so that
  // only restore() can throw in them.
  const auto restore = [&](const net::PeerProtocol::State& s) {
    auto p = std::make_unique<net::PeerProtocol>(self, std::vector<int>{1}, 2, schedule, net::ProtocolOptions{},
                                                 transport);
    return [p = std::move(p), s] { p->restore(s); };
  };
  net::PeerProtocol::State s;
  s.sent = {{1, 2}, {3, 4}};
  s.sent_first = 28;  // rounds 28 and 29: the last two
  EXPECT_NO_THROW(restore(s)());
  for (std::int64_t first : {std::numeric_limits<std::int64_t>::max() - 1, std::int64_t{29}, std::int64_t{-1}}) {
    s.sent_first = first;
    auto call = restore(s);
    EXPECT_THROW(call(), core::InvalidArgument) << first;
  }
  s.sent_first = 28;
  net::PeerProtocol::State::Lane lane;
  lane.agent = 1;
  lane.rounds = {{5, 6}, {}};
  lane.first = 28;
  s.received = {lane};
  EXPECT_NO_THROW(restore(s)());
  s.received[0].first = std::numeric_limits<std::int64_t>::max();
  auto call = restore(s);
  EXPECT_THROW(call(), core::InvalidArgument);
}

}  // namespace

// ---- the lockstep combine protocol (dds.combine_protocol: lockstep; docs/dds.md) ------------
// Over MemoryNetwork every message may be lost, hellos and re-requests too (DDS carries those
// reliably): the protocol must still end with the simulator's bits.

TEST_F(Faults, LockstepOnAPerfectNetworkSendsNothingExtraAndGivesTheSimulatorsBits) {
  Swarm s(small_config(6, true), true);
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_EQ(s.total(&net::ProtocolCounters::retransmitted), 0u);
  EXPECT_EQ(s.total(&net::ProtocolCounters::resend_requests), 0u);
  EXPECT_EQ(s.total(&net::ProtocolCounters::duplicates), 0u);
}

// Random loss of vectors (20% and 40% of every copy), with duplicates and reordering on top:
// the re-sends repair every round within a few retransmission timeouts, far sooner than a
// re-request period, and the bits are the simulator's for all three algorithms.
TEST_F(Faults, LockstepRepairsTwentyAndFortyPercentLossDuplicatesAndReordering) {
  for (const double loss : {0.2, 0.4}) {
    SCOPED_TRACE(loss);
    Swarm s(small_config(6, true), true, 11);
    net::Fault drop{net::Fault::Action::kDrop, -1, -1, net::MessageKind::kVector};
    drop.count = std::numeric_limits<int>::max();
    drop.probability = loss;
    net::Fault dup = drop;
    dup.action = net::Fault::Action::kDuplicate;
    dup.probability = 0.05;
    net::Fault hold = drop;
    hold.action = net::Fault::Action::kHold;
    hold.probability = 0.05;
    hold.release_after_s = 0.003;  // overtaken by later messages
    for (const auto& f : {drop, dup, hold}) s.net().add_fault(f);
    const auto t0 = s.net().clock().now();
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_GT(s.net().stats().dropped, 100u);
    EXPECT_GT(s.total(&net::ProtocolCounters::retransmitted), s.net().stats().dropped / 4);
    EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
    // Injected time, so this is exact and no timing assertion: the mean round took a fraction of
    // the re-request period that would otherwise repair it (resend_after_s = 0.5 here). With
    // this seed: 4.1 ms at 20% and 42 ms at 40% (each re-send is lost 40% of the time too, and
    // the timer doubles), against a 2 ms minimum timeout.
    const double per_round = std::chrono::duration<double>(s.net().clock().now() - t0).count() /
                             static_cast<double>(s.schedule().rounds());
    EXPECT_LT(per_round, 0.5 / 5) << "mean simulated round time";
  }
}

// The last round has no next round whose vector would acknowledge it: the end barrier keeps
// re-sending the last vectors until every neighbour says it finished. Here every neighbour loses
// agent 1's last vector three times, and hellos are lost too.
TEST_F(Faults, LockstepEndBarrierRepairsALostLastVector) {
  Swarm s(small_config(3), true);
  s.set_leave_when_done(false);
  const std::int64_t last = s.schedule().rounds() - 1;
  s.net().add_fault({net::Fault::Action::kDrop, 1, -1, net::MessageKind::kVector, last, 3 * 4});
  s.net().add_fault({net::Fault::Action::kDrop, -1, -1, net::MessageKind::kHello, -1, 15});
  ASSERT_TRUE(s.drive());
  s.expect_bit_identical_to_simulator();
  EXPECT_GE(s.net().protocol(1).counters().retransmitted, 1u);
}

TEST_F(Faults, LockstepKillsAndRestartsFromCheckpointsUnderLossGiveTheSimulatorsBits) {
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    SCOPED_TRACE(seed);
    core::Rng rng(seed);
    Swarm s(small_config(5), true, seed);
    net::Fault drop{net::Fault::Action::kDrop, -1, -1, net::MessageKind::kVector};
    drop.count = std::numeric_limits<int>::max();
    drop.probability = 0.2;
    s.net().add_fault(drop);
    const int victim = static_cast<int>(rng.below(static_cast<std::uint64_t>(s.K())));
    const std::int64_t at = static_cast<std::int64_t>(rng.below(static_cast<std::uint64_t>(s.schedule().rounds())));
    ASSERT_TRUE(s.drive([&] { return s.round_of(victim) >= at; }));
    if (s.runner(victim).phase() != core::RunnerPhase::kDone) {
      s.kill(victim);
      const auto t = s.net().clock().now() + std::chrono::seconds(3);  // beyond the lease
      ASSERT_TRUE(s.drive([&] { return s.net().clock().now() >= t; }));
      s.restart(victim);
    }
    ASSERT_TRUE(s.drive());
    s.expect_bit_identical_to_simulator();
    EXPECT_EQ(s.total(&net::ProtocolCounters::replay_mismatches), 0u);
  }
}

namespace {

/// Two protocol endpoints, 0 and 1, wired by hand: what each sends is kept until delivered.
struct Pair {
  struct Capture final : net::PeerTransport {
    std::vector<net::PeerMessage> sent;
    void send(const net::PeerMessage& m) override { sent.push_back(m); }
  };
  core::RoundSchedule schedule{1, 100, 1};
  Capture ta, tb;
  std::unique_ptr<net::PeerProtocol> a, b;
  net::TimePoint t = net::TimePoint{} + std::chrono::hours(1);

  /// b speaks combine protocol `protocol_b` (its build says `software_b`).
  Pair(bool lockstep_a, bool lockstep_b, std::uint32_t protocol_b = net::kProtocolVersion,
       const std::string& software_b = "fdpe test-b") {
    net::ProtocolOptions o;
    o.log_interval_s = 1e6;
    o.lockstep = lockstep_a;
    a = std::make_unique<net::PeerProtocol>(
        net::PeerIdentity{0, "pair", net::make_incarnation(1, 1), 7, net::kProtocolVersion, "fdpe test-a"},
        std::vector<int>{1}, 2, schedule, o, ta);
    o.lockstep = lockstep_b;
    b = std::make_unique<net::PeerProtocol>(net::PeerIdentity{1, "pair", net::make_incarnation(1, 2), 7, protocol_b, software_b},
                                            std::vector<int>{0}, 2, schedule, o, tb);
  }
  /// Delivers everything sent so far; vectors of b of round `drop_b_round` are lost.
  void deliver(std::int64_t drop_b_round = -1) {
    auto sa = std::move(ta.sent), sb = std::move(tb.sent);
    ta.sent.clear();
    tb.sent.clear();
    for (const auto& m : sa) b->on_message(m, t);
    for (const auto& m : sb)
      if (!(m.kind == net::MessageKind::kVector && schedule.index(m.tag) == drop_b_round)) a->on_message(m, t);
  }
  /// Both handshakes, delivering everything, until neither is pending (or 10 tries).
  std::pair<core::ExchangeStatus, core::ExchangeStatus> start_until_decided() {
    core::ExchangeStatus sa = core::ExchangeStatus::kPending, sb = sa;
    for (int i = 0; i < 10 && (sa == core::ExchangeStatus::kPending || sb == core::ExchangeStatus::kPending); ++i) {
      if (sa == core::ExchangeStatus::kPending) sa = a->start(0, t);
      if (sb == core::ExchangeStatus::kPending) sb = b->start(0, t);
      deliver();
    }
    return {sa, sb};
  }
  void handshake() {
    for (int i = 0; i < 10; ++i) {
      const auto sa = a->start(0, t), sb = b->start(0, t);
      deliver();
      if (sa == core::ExchangeStatus::kOk && sb == core::ExchangeStatus::kOk) return;
    }
    FAIL() << "no handshake";
  }
  static net::Clock::duration ms(double x) {
    return std::chrono::duration_cast<net::Clock::duration>(std::chrono::duration<double>(x * 1e-3));
  }
  /// Rounds [from, to), each `step_ms` after the previous, nothing lost: both collect at once.
  ::testing::AssertionResult clean_rounds(std::int64_t from, std::int64_t to, double step_ms) {
    const std::vector<const double*>* out = nullptr;
    for (std::int64_t r = from; r < to; ++r) {
      t += ms(step_ms);
      a->publish(r, {1.0 * r, 2.0}, t);
      b->publish(r, {3.0 * r, 4.0}, t);
      deliver();
      if (a->collect(r, t, out) != core::ExchangeStatus::kOk || b->collect(r, t, out) != core::ExchangeStatus::kOk)
        return ::testing::AssertionFailure() << "round " << r << " did not complete";
    }
    return ::testing::AssertionSuccess();
  }
  static std::size_t vectors(const std::vector<net::PeerMessage>& ms) {
    std::size_t n = 0;
    for (const auto& m : ms) n += m.kind == net::MessageKind::kVector;
    return n;
  }
};

}  // namespace

// The retransmission timeout follows the measured round time (twice the shortest recent round),
// fires once per timeout with the last two vectors, and backs off by doubling.
TEST(LockstepProtocol, TheRetransmissionTimeoutFollowsTheRoundTimeAndBacksOff) {
  runtime::init_logging("test_faults", -1, "error");
  Pair p(true, true);
  p.handshake();
  EXPECT_DOUBLE_EQ(p.a->retransmit_timeout_s(), 0.05);  // nothing measured yet
  const std::vector<const double*>* out = nullptr;
  const auto ms = &Pair::ms;
  ASSERT_TRUE(p.clean_rounds(0, 30, 10));
  // Rounds of 10 ms: twice the shortest round.
  EXPECT_NEAR(p.a->retransmit_timeout_s(), 0.020, 1e-6);
  // Rounds slowed by something else (a loss elsewhere, a checkpoint) do not raise it: a timeout
  // from the mean would grow with every loss.
  ASSERT_TRUE(p.clean_rounds(30, 34, 100));
  EXPECT_NEAR(p.a->retransmit_timeout_s(), 0.020, 1e-6);
  EXPECT_EQ(p.a->counters().retransmitted, 0u);
  const double rto = p.a->retransmit_timeout_s();

  // Round 34: b's vector is lost. a waits; nothing is re-sent before the timeout.
  p.t += ms(10);
  p.a->publish(34, {34.0, 2.0}, p.t);
  p.b->publish(34, {90.0, 4.0}, p.t);
  p.deliver(34);
  const auto wait_start = p.t;
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  EXPECT_LE(p.a->next_deadline(), wait_start + ms(rto * 1e3 + 0.001));
  p.t = wait_start + ms(rto * 1e3 * 0.9);
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  EXPECT_EQ(Pair::vectors(p.ta.sent), 0u);
  // At the timeout: the last two vectors (rounds 33 and 34), once.
  p.t = wait_start + ms(rto * 1e3 + 0.01);
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  ASSERT_EQ(Pair::vectors(p.ta.sent), 2u);
  EXPECT_EQ(p.schedule.index(p.ta.sent[0].tag), 33);
  EXPECT_EQ(p.schedule.index(p.ta.sent[1].tag), 34);
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  EXPECT_EQ(Pair::vectors(p.ta.sent), 2u);
  // The next one after twice the timeout.
  p.t += ms(rto * 1e3 * 1.9);
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  EXPECT_EQ(Pair::vectors(p.ta.sent), 2u);
  p.t += ms(rto * 1e3 * 0.2);
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kPending);
  EXPECT_EQ(Pair::vectors(p.ta.sent), 4u);
  EXPECT_EQ(p.a->counters().retransmit_timeouts, 2u);
  EXPECT_EQ(p.a->counters().retransmitted, 4u);
  // b re-sends too once it waits (for a's round 35, which a cannot compute): a completes.
  p.ta.sent.clear();
  p.b->publish(35, {93.0, 4.0}, p.t);  // b has a's round 34 and moved on
  ASSERT_EQ(p.b->collect(35, p.t, out), core::ExchangeStatus::kPending);
  p.t += ms(60);
  ASSERT_EQ(p.b->collect(35, p.t, out), core::ExchangeStatus::kPending);
  p.deliver();
  ASSERT_EQ(p.a->collect(34, p.t, out), core::ExchangeStatus::kOk);
  EXPECT_EQ(out->at(0)[0], 90.0);
}

// Rounds longer than the initial 50 ms timeout: the first rounds re-send, and those rounds are
// measured all the same (they are long, which a shortest-of estimator tolerates), so the timeout
// grows past the round time instead of re-sending 50, 100, 200 ms into every round.
TEST(LockstepProtocol, RoundsLongerThanTheInitialTimeoutRaiseIt) {
  runtime::init_logging("test_faults", -1, "error");
  Pair p(true, true);
  p.handshake();
  const std::vector<const double*>* out = nullptr;
  const auto ms = &Pair::ms;
  for (std::int64_t r = 0; r < 6; ++r) {
    p.a->publish(r, {1.0 * r, 2.0}, p.t);
    ASSERT_EQ(p.a->collect(r, p.t, out), core::ExchangeStatus::kPending);
    p.t += ms(200);  // b is slow: its vector comes 200 ms later
    ASSERT_EQ(p.a->collect(r, p.t, out), core::ExchangeStatus::kPending);
    p.b->publish(r, {3.0 * r, 4.0}, p.t);
    p.deliver();
    ASSERT_EQ(p.a->collect(r, p.t, out), core::ExchangeStatus::kOk) << r;
    ASSERT_EQ(p.b->collect(r, p.t, out), core::ExchangeStatus::kOk) << r;
  }
  // Rounds 0 and 1 re-sent (once each: a looks at the time once in the wait; round 1 still had
  // the initial timeout, as round 0 is not measured) and no re-sent vector completed them: each
  // raised the factor by 1.25, to 3.125; the timeout is at most twice the longest round.
  EXPECT_EQ(p.a->counters().retransmit_timeouts, 2u);
  EXPECT_EQ(p.a->counters().unrepaired_timeouts, 2u);
  EXPECT_EQ(p.a->retransmit_factor(), 2.0 * 1.25 * 1.25);
  EXPECT_NEAR(p.a->retransmit_timeout_s(), 2 * 0.2, 1e-9);
}

// A CPU-bound swarm: rounds spread far beyond twice the shortest, and nothing is lost. Every
// round whose timer fires without a loss raises the factor, until slow rounds no longer re-send;
// it stops at retransmit_factor_max.
TEST(LockstepProtocol, SlowRoundsWithoutLossRaiseTheFactorUpToItsMaximum) {
  runtime::init_logging("test_faults", -1, "error");
  Pair p(true, true);
  p.handshake();
  ASSERT_TRUE(p.clean_rounds(0, 32, 1.0));  // the shortest round: 1 ms; nothing lost: the quiet floor
  EXPECT_NEAR(p.a->retransmit_timeout_s(), net::ProtocolOptions{}.retransmit_quiet_min_s, 1e-9);
  const std::vector<const double*>* out = nullptr;
  auto slow_round = [&](std::int64_t r) {  // b's vector comes 30 ms after a's, unlost
    p.a->publish(r, {1.0 * r, 2.0}, p.t);
    (void)p.a->collect(r, p.t, out);
    for (int i = 0; i < 30; ++i) {
      p.t += Pair::ms(1);
      (void)p.a->collect(r, p.t, out);
    }
    p.b->publish(r, {3.0 * r, 4.0}, p.t);
    p.deliver();
    return p.a->collect(r, p.t, out) == core::ExchangeStatus::kOk && p.b->collect(r, p.t, out) == core::ExchangeStatus::kOk;
  };
  std::int64_t r = 32;
  std::uint64_t resends_before = 0;
  for (; r < 60; ++r) {
    resends_before = p.a->counters().retransmit_timeouts;
    ASSERT_TRUE(slow_round(r)) << r;
    if (p.a->counters().retransmit_timeouts == resends_before) break;  // the round re-sent nothing
  }
  // 2 ms x 1.25^n > 30 ms from n = 13 on: some 13 rounds re-sent, then none.
  ASSERT_LT(r, 60) << "slow rounds kept re-sending";
  EXPECT_GE(p.a->counters().unrepaired_timeouts, 12u);
  const std::uint64_t settled = p.a->counters().retransmit_timeouts;
  for (std::int64_t k = r + 1; k < r + 10; ++k) ASSERT_TRUE(slow_round(k));
  EXPECT_EQ(p.a->counters().retransmit_timeouts, settled);
  // (The cap at twice the longest round does not bind here: RoundsLongerThanTheInitialTimeout-
  // RaiseIt checks it.)
  // Far slower rounds (2 s, still nothing lost): the factor climbs to its maximum and stays
  // there; the timeout stops at dds.resend_after_s (the window of 32 now holds slow rounds only).
  for (std::int64_t k = r + 10; k < r + 40; ++k) {
    p.a->publish(k, {1.0, 2.0}, p.t);
    (void)p.a->collect(k, p.t, out);
    for (int j = 0; j < 40; ++j) {
      p.t += Pair::ms(50);
      (void)p.a->collect(k, p.t, out);
    }
    p.b->publish(k, {3.0, 4.0}, p.t);
    p.deliver();
    ASSERT_EQ(p.a->collect(k, p.t, out), core::ExchangeStatus::kOk) << k;
    ASSERT_EQ(p.b->collect(k, p.t, out), core::ExchangeStatus::kOk) << k;
  }
  EXPECT_EQ(p.a->retransmit_factor(), net::ProtocolOptions{}.retransmit_factor_max);
  EXPECT_EQ(p.a->retransmit_timeout_s(), net::ProtocolOptions{}.retransmit_max_s);
}

// A round that a re-sent vector completed saw a loss: the factor halves, so that the next loss
// is repaired quickly again.
TEST(LockstepProtocol, ARoundThatARepeatCompletedHalvesTheFactor) {
  runtime::init_logging("test_faults", -1, "error");
  Pair p(true, true);
  p.handshake();
  ASSERT_TRUE(p.clean_rounds(0, 32, 10.0));  // the shortest round: 10 ms, timeout 20 ms
  const std::vector<const double*>* out = nullptr;
  // Four slow rounds without loss (b 45 ms late): each fires and raises the factor.
  for (std::int64_t r = 32; r < 36; ++r) {
    p.t += Pair::ms(10);
    p.a->publish(r, {1.0 * r, 2.0}, p.t);
    (void)p.a->collect(r, p.t, out);
    p.t += Pair::ms(45);
    (void)p.a->collect(r, p.t, out);
    p.b->publish(r, {3.0 * r, 4.0}, p.t);
    p.deliver();
    ASSERT_EQ(p.a->collect(r, p.t, out), core::ExchangeStatus::kOk);
    ASSERT_EQ(p.b->collect(r, p.t, out), core::ExchangeStatus::kOk);
  }
  ASSERT_EQ(p.a->counters().unrepaired_timeouts, 4u);
  const double raised = p.a->retransmit_timeout_s();
  EXPECT_NEAR(raised, 2.0 * 1.25 * 1.25 * 1.25 * 1.25 * 0.010, 1e-9);
  // Round 36: b's vector is lost; b re-sends it when its own timer fires; a completes with the
  // repeat: the factor halves.
  p.t += Pair::ms(10);
  p.a->publish(36, {36.0, 2.0}, p.t);
  p.b->publish(36, {108.0, 4.0}, p.t);
  p.deliver(36);
  ASSERT_EQ(p.a->collect(36, p.t, out), core::ExchangeStatus::kPending);
  ASSERT_EQ(p.b->collect(36, p.t, out), core::ExchangeStatus::kOk);
  p.b->publish(37, {111.0, 4.0}, p.t);
  ASSERT_EQ(p.b->collect(37, p.t, out), core::ExchangeStatus::kPending);
  p.t += Pair::ms(25);  // past b's timeout (20 ms), before a's (49 ms)
  ASSERT_EQ(p.b->collect(37, p.t, out), core::ExchangeStatus::kPending);
  p.deliver();
  ASSERT_EQ(p.a->collect(36, p.t, out), core::ExchangeStatus::kOk);
  EXPECT_EQ(out->at(0)[0], 108.0);
  EXPECT_EQ(p.a->counters().unrepaired_timeouts, 4u);
  EXPECT_NEAR(p.a->retransmit_timeout_s(), raised / 2, 1e-9);
}

// On a quiet link the timeout's floor is retransmit_quiet_min_s (10 ms), not retransmit_min_s
// (2 ms): a timer due before the kernel's next tick costs two traps per round on a VM. A repair
// brings the 2 ms floor back (on the side whose round a re-sent vector completed, and on the side
// asked to re-send), and retransmit_quiet_after_s without one takes it away again.
TEST(LockstepProtocol, OnAQuietLinkTheTimeoutsFloorIsHigherUntilALossIsRepaired) {
  runtime::init_logging("test_faults", -1, "error");
  const net::ProtocolOptions o;
  ASSERT_GT(o.retransmit_quiet_min_s, 2 * 0.001);
  Pair p(true, true);
  p.handshake();
  ASSERT_TRUE(p.clean_rounds(0, 32, 1.0));  // rounds of 1 ms: twice that is the 2 ms floor
  EXPECT_NEAR(p.a->retransmit_timeout_s(), o.retransmit_quiet_min_s, 1e-9);
  EXPECT_NEAR(p.b->retransmit_timeout_s(), o.retransmit_quiet_min_s, 1e-9);

  // Round 32: b's vector is lost. b has a's and moves on; its round-33 vector tells a that b is
  // ahead, so a asks at once, b re-sends, and a's round 32 completes with the repeat.
  const std::vector<const double*>* out = nullptr;
  p.t += Pair::ms(1);
  p.a->publish(32, {32.0, 2.0}, p.t);
  p.b->publish(32, {96.0, 4.0}, p.t);
  p.deliver(32);
  ASSERT_EQ(p.b->collect(32, p.t, out), core::ExchangeStatus::kOk);
  p.b->publish(33, {99.0, 4.0}, p.t);
  ASSERT_EQ(p.b->collect(33, p.t, out), core::ExchangeStatus::kPending);
  ASSERT_EQ(p.a->collect(32, p.t, out), core::ExchangeStatus::kPending);
  for (int i = 0; i < 4 && p.a->collect(32, p.t, out) != core::ExchangeStatus::kOk; ++i) {
    p.t += Pair::ms(0.1);
    p.deliver();
  }
  ASSERT_EQ(p.a->collect(32, p.t, out), core::ExchangeStatus::kOk);
  EXPECT_EQ(out->at(0)[0], 96.0);
  EXPECT_GE(p.a->counters().resend_requests, 1u);
  EXPECT_EQ(p.a->counters().retransmit_timeouts, 0u);  // repaired without waiting for a timer
  EXPECT_NEAR(p.a->retransmit_timeout_s(), o.retransmit_min_s, 1e-9);
  EXPECT_NEAR(p.b->retransmit_timeout_s(), o.retransmit_min_s, 1e-9);

  // Round 33 on, nothing lost for longer than retransmit_quiet_after_s: quiet again.
  p.a->publish(33, {33.0, 2.0}, p.t);
  p.deliver();
  ASSERT_EQ(p.a->collect(33, p.t, out), core::ExchangeStatus::kOk);  // b's came before
  ASSERT_EQ(p.b->collect(33, p.t, out), core::ExchangeStatus::kOk);
  const int quiet_rounds = static_cast<int>(o.retransmit_quiet_after_s / 0.050) + 2;
  ASSERT_LT(34 + quiet_rounds, 100);
  ASSERT_TRUE(p.clean_rounds(34, 34 + quiet_rounds / 2, 50.0));
  EXPECT_NEAR(p.a->retransmit_timeout_s(), o.retransmit_min_s, 1e-9);  // half the spell: still repairing
  ASSERT_TRUE(p.clean_rounds(34 + quiet_rounds / 2, 34 + quiet_rounds, 50.0));
  // Round 33 completed at once (a sample of 0 ms among the last 32): the floor alone sets it.
  EXPECT_NEAR(p.a->retransmit_timeout_s(), o.retransmit_quiet_min_s, 1e-9);
  EXPECT_NEAR(p.b->retransmit_timeout_s(), o.retransmit_quiet_min_s, 1e-9);
}

TEST(LockstepProtocol, NeighboursOnDifferentCombineProtocolsRefuseEachOtherNamingIt) {
  runtime::init_logging("test_faults", -1, "error");
  Pair p(true, false);
  const auto [sa, sb] = p.start_until_decided();
  EXPECT_EQ(sa, core::ExchangeStatus::kFailed);
  EXPECT_EQ(sb, core::ExchangeStatus::kFailed);
  EXPECT_EQ(p.a->failure(), net::PeerProtocol::Failure::kConfigMismatch);
  EXPECT_EQ(p.b->failure(), net::PeerProtocol::Failure::kConfigMismatch);
  EXPECT_EQ(p.a->lost_agent(), 1);
  EXPECT_EQ(p.b->lost_agent(), 0);
}

// A fleet of mixed builds: neighbours that speak different combine protocols refuse each other at
// the handshake, and the log line names both builds and both protocol versions.
TEST(PeerProtocolVersion, NeighboursOnDifferentProtocolVersionsRefuseEachOtherNamingBoth) {
  const std::string log = (std::filesystem::temp_directory_path() / ("fdpe-protocol-" + std::to_string(getpid()) + ".log")).string();
  runtime::init_logging("test_faults", -1, "error");
  runtime::add_log_file(log);
  Pair p(false, false, net::kProtocolVersion + 1, "fdpe 9.9.9 (commit 0123456789ab)");
  const auto [sa, sb] = p.start_until_decided();
  EXPECT_EQ(sa, core::ExchangeStatus::kFailed);
  EXPECT_EQ(sb, core::ExchangeStatus::kFailed);
  EXPECT_EQ(p.a->failure(), net::PeerProtocol::Failure::kProtocolMismatch);
  EXPECT_EQ(p.b->failure(), net::PeerProtocol::Failure::kProtocolMismatch);
  EXPECT_EQ(p.a->lost_agent(), 1);
  std::ifstream in(log);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string v = std::to_string(net::kProtocolVersion), w = std::to_string(net::kProtocolVersion + 1);
  EXPECT_NE(text.find("neighbour 1 runs fdpe 9.9.9 (commit 0123456789ab), combine protocol " + w +
                      "; this agent runs fdpe test-a, combine protocol " + v),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("neighbour 0 runs fdpe test-a, combine protocol " + v +
                      "; this agent runs fdpe 9.9.9 (commit 0123456789ab), combine protocol " + w),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("\"reason\":\"protocol_mismatch\""), std::string::npos) << text;
  std::filesystem::remove(log);
}
