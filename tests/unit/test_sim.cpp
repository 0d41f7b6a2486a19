// The simulator on the presets: convergence, consensus, baselines, divergence, determinism,
// and the fdpe-sim executable's outputs and exit codes.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "fdpe/core/errors.hpp"

#include "../support/process.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/sim/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {
const std::string kConfigDir = FDPE_CONFIG_DIR;

config::RunConfig run_named(const config::Config& c, const std::string& name) {
  for (const auto& r : c.algorithm.runs)
    if (r.name == name) return r;
  throw std::runtime_error("no run " + name);
}
}  // namespace

TEST(Simulator, SmallPresetFastDiffusionConvergesLinearlyWithConsensusAndBaselinesLag) {
  const auto cfg = config::load_config(kConfigDir + "/small.yaml");
  const auto sc = sim::build_scenario(cfg);
  const auto fd = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  const auto gtd2 = sim::run_simulation(sc, cfg, run_named(cfg, "gtd2"), 1);
  const auto alg2 = sim::run_simulation(sc, cfg, run_named(cfg, "alg2"), 2);
  ASSERT_FALSE(fd.diverged) << fd.error;
  ASSERT_EQ(fd.curve.size(), 1001u);
  const double start = fd.curve.front().sq_emp_error;
  // Stated target: below 1e-12 of the initial error within the preset's 1000 epochs...
  EXPECT_LT(fd.curve.back().sq_emp_error, 1e-12 * start);
  // ...and linear: every 200 epochs the error shrinks by at least 10x.
  for (std::size_t e = 200; e <= 1000; e += 200)
    EXPECT_LT(fd.curve[e].sq_emp_error, 0.1 * fd.curve[e - 200].sq_emp_error) << "epoch " << e;
  // Every agent reaches consensus.
  EXPECT_LT(fd.curve.back().disagreement, 1e-15);
  for (const auto& th : fd.final_theta) EXPECT_LT((th - sc.empirical.theta).squaredNorm(), 1e-10);
  // Baselines are at least 100x worse at the same epoch.
  EXPECT_GT(gtd2.curve.back().sq_emp_error, 100 * fd.curve.back().sq_emp_error);
  EXPECT_GT(alg2.curve.back().sq_emp_error, 100 * fd.curve.back().sq_emp_error);
}

TEST(Simulator, PaperPresetDivergenceIsDetected) {
  auto cfg = config::load_config(kConfigDir + "/auv-paper.yaml");
  cfg.algorithm.epochs = 300;
  const auto sc = sim::build_scenario(cfg);
  const auto fd = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  ASSERT_TRUE(fd.diverged);
  EXPECT_GE(fd.diverged_epoch, 0);
  EXPECT_LT(fd.diverged_epoch, 300);
  EXPECT_NE(fd.error.find("epoch " + std::to_string(fd.diverged_epoch)), std::string::npos) << fd.error;
  EXPECT_EQ(static_cast<std::int64_t>(fd.curve.size()), fd.diverged_epoch + 1);  // what happened before
}

TEST(Simulator, SameSeedSameBitsDifferentSeedDifferentBits) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = 20;
  const auto run = run_named(cfg, "fast_diffusion");
  const auto a = sim::run_simulation(sim::build_scenario(cfg), cfg, run, 0);
  const auto b = sim::run_simulation(sim::build_scenario(cfg), cfg, run, 0);
  cfg.swarm.seed += 1;
  const auto c = sim::run_simulation(sim::build_scenario(cfg), cfg, run, 0);
  for (std::size_t k = 0; k < a.final_theta.size(); ++k) {
    for (int m = 0; m < 3; ++m) {
      EXPECT_EQ(std::memcmp(&a.final_theta[k](m), &b.final_theta[k](m), sizeof(double)), 0);
      EXPECT_NE(a.final_theta[k](m), c.final_theta[k](m));
    }
  }
}

TEST(Simulator, TopologySeedChoosesTheGraphAloneAndDefaultsToTheSwarmSeed) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  const auto base = sim::build_network(cfg);
  cfg.topology.seed = cfg.swarm.seed;  // explicit default: the same graph
  EXPECT_EQ(sim::build_network(cfg).graph.neighbours, base.graph.neighbours);
  EXPECT_EQ(sim::build_network(cfg).graph.positions, base.graph.positions);
  cfg.topology.seed = cfg.swarm.seed + 1;  // another graph ...
  EXPECT_NE(sim::build_network(cfg).graph.positions, base.graph.positions);
  // ... while swarm.seed alone still decides the data: same transitions with either graph.
  cfg.algorithm.epochs = 1;
  const auto a = sim::build_scenario(cfg);
  cfg.topology.seed.reset();
  const auto b = sim::build_scenario(cfg);
  ASSERT_EQ(a.raw.size(), b.raw.size());
  for (std::size_t k = 0; k < a.raw.size(); ++k) EXPECT_EQ(a.raw[k].rewards, b.raw[k].rewards) << "agent " << k;
}

TEST(Simulator, TopologyErrorsAreOneLine) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.topology.radius = 0.01;
  cfg.topology.max_attempts = 3;
  try {
    sim::build_scenario(cfg);
    FAIL();
  } catch (const core::TopologyError& e) {
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("in 3 attempts"), std::string::npos) << e.what();
  }
}

TEST(SimCli, DefaultLikeRunWritesEveryOutputAndPaperPresetExitsWithTheDivergenceCode) {
  const fs::path out = fs::temp_directory_path() / ("fdpe-sim-test-" + std::to_string(getpid()));
  fs::remove_all(out);
  {
    test::Process p({FDPE_SIM_BIN, "--config", kConfigDir + "/small.yaml", "--out", (out / "small").string(),
                     "--epochs", "50"},
                    (out.string() + ".small.out"), (out.string() + ".small.err"));
    ASSERT_EQ(p.wait(120), 0) << p.err();
    for (const char* f : {"summary.json", "final_theta.csv", "curves/fast_diffusion.csv", "curves/gtd2.csv",
                          "curves/alg2.csv", "figure1.png", "dataset/features.csv", "dataset/meta.json",
                          "dataset/combination_matrix.csv"})
      EXPECT_TRUE(fs::exists(out / "small" / f)) << f;
    EXPECT_NE(p.out().find("fast_diffusion"), std::string::npos);
  }
  {
    test::Process p({FDPE_SIM_BIN, "--config", kConfigDir + "/auv-paper.yaml", "--out", (out / "paper").string(),
                     "--epochs", "300", "--only", "fast_diffusion"},
                    (out.string() + ".paper.out"), (out.string() + ".paper.err"));
    EXPECT_EQ(p.wait(120), 4) << p.err();
    EXPECT_NE(p.out().find("DIVERGED"), std::string::npos) << p.out();
    EXPECT_TRUE(fs::exists(out / "paper" / "figure1.png"));
  }
  {
    const fs::path bad = out / "bad.yaml";
    std::ofstream(bad) << "swarm:\n  agents: -3\n";
    test::Process p({FDPE_SIM_BIN, "--config", bad.string()}, out.string() + ".bad.out", out.string() + ".bad.err");
    EXPECT_EQ(p.wait(60), 2);
    const std::string err = p.err();
    EXPECT_NE(err.find("bad.yaml:2: swarm.agents"), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  }
  fs::remove_all(out);
  for (const char* f : {".small.out", ".small.err", ".paper.out", ".paper.err", ".bad.out", ".bad.err"})
    fs::remove(out.string() + f);
}
