// The simulator on the presets: convergence, consensus, baselines, divergence, determinism,
// the fdpe-sim executable's outputs and exit codes, and each preset's final theta against the bits
// recorded in tests/data/preset-final-theta.sha256.
#include <gtest/gtest.h>

#include <openssl/evp.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>
#include <nlohmann/json.hpp>

#include "fdpe/core/errors.hpp"

#include "../support/process.hpp"
#include "../support/temp_dir.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/problem/scenario.hpp"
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
  const auto sc = problem::build_scenario(cfg);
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
  const auto sc = problem::build_scenario(cfg);
  const auto fd = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  ASSERT_TRUE(fd.diverged);
  EXPECT_GE(fd.diverged_epoch, 0);
  EXPECT_LT(fd.diverged_epoch, 300);
  EXPECT_NE(fd.error.find("epoch " + std::to_string(fd.diverged_epoch)), std::string::npos) << fd.error;
  EXPECT_EQ(static_cast<std::int64_t>(fd.curve.size()), fd.diverged_epoch + 1);  // what happened before
}

TEST(Simulator, ErrorGrowthMarksTheFirstEpochAboveTheFactor) {
  problem::RunResult r;
  r.kind = core::AlgorithmKind::kGtd2;
  for (double e : {50.0, 60.0, 4e5, 6e5, 1e9}) {
    problem::EpochMetrics m;
    m.epoch = static_cast<std::int64_t>(r.curve.size());
    m.sq_emp_error = e;
    r.curve.push_back(m);
  }
  problem::RunResult kept = r;
  EXPECT_FALSE(problem::detect_error_growth(kept, 1e8));  // 1e9 < 1e8 x 50
  EXPECT_FALSE(kept.diverged);
  ASSERT_TRUE(problem::detect_error_growth(r, 1e4));  // 4e5 < 5e5 < 6e5
  EXPECT_TRUE(r.diverged);
  EXPECT_EQ(r.diverged_epoch, 3);
  EXPECT_EQ(r.error,
            "gtd2 diverged: its mean squared empirical error grew from 50 at epoch 0 to 6e+05 at epoch 3, more than "
            "algorithm.divergence_growth = 1e+04 times");
  EXPECT_EQ(r.curve.size(), 5u);  // the curve stays whole
  EXPECT_FALSE(problem::detect_error_growth(r, 1e4)) << "already diverged";
}

TEST(Simulator, ARunWhoseErrorExplodesBelowTheNormBoundIsReportedDiverged) {
  // The paper's literal steps with the norm bound out of reach: the iterate stays finite for the
  // epochs run, while the error grows by many orders of magnitude.
  auto cfg = config::load_config(kConfigDir + "/auv-paper.yaml");
  cfg.algorithm.epochs = 300;
  const auto sc = problem::build_scenario(cfg);
  const auto by_norm = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  ASSERT_TRUE(by_norm.diverged);
  ASSERT_EQ(by_norm.error.find("divergence_growth"), std::string::npos) << "the norm bound fires first by default";
  cfg.algorithm.divergence_norm = 1e300;
  cfg.algorithm.epochs = by_norm.diverged_epoch + 1;
  const auto fd = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  ASSERT_TRUE(fd.diverged) << "squared error " << fd.curve.back().sq_emp_error << " from " << fd.curve.front().sq_emp_error;
  EXPECT_NE(fd.error.find("algorithm.divergence_growth"), std::string::npos) << fd.error;
  EXPECT_LE(fd.diverged_epoch, by_norm.diverged_epoch);
  EXPECT_EQ(static_cast<std::int64_t>(fd.curve.size()), cfg.algorithm.epochs + 1);  // ran to the end
  EXPECT_GT(fd.curve[static_cast<std::size_t>(fd.diverged_epoch)].sq_emp_error,
            cfg.algorithm.divergence_growth * fd.curve.front().sq_emp_error);
}

TEST(Simulator, MdpRegionsTheNetworkConvergesWhereNoAgentAloneCan) {
  auto cfg = config::load_config(kConfigDir + "/mdp-regions.yaml");
  cfg.algorithm.epochs = 60;
  const auto sc = problem::build_scenario(cfg);
  ASSERT_TRUE(sc.mdp.has_value());
  EXPECT_LT(sc.mdp->bellman_residual, 1e-12);
  // The network: linear convergence to theta_emp, and theta_emp close to theta_o.
  const auto run = run_named(cfg, "fast_diffusion");
  const auto fd = sim::run_simulation(sc, cfg, run, 0);
  ASSERT_FALSE(fd.diverged) << fd.error;
  EXPECT_LT(fd.curve.back().sq_emp_error, 1e-15 * fd.curve.front().sq_emp_error);
  for (std::size_t e = 10; e <= 40; e += 10)
    EXPECT_LT(fd.curve[e].sq_emp_error, 0.05 * fd.curve[e - 10].sq_emp_error) << "epoch " << e;
  const double target = sc.theta_o.squaredNorm();
  EXPECT_LT((sc.empirical.theta - sc.theta_o).squaredNorm(), 0.01 * target);
  // No agent sees every state, and each one's own problem is singular.
  ASSERT_EQ(sc.lone.size(), 12u);
  for (const auto& a : sc.lone) {
    EXPECT_LT(a.states_seen, sc.model.mdp->S()) << "agent " << a.agent;
    EXPECT_FALSE(a.conditioning.well_posed()) << "agent " << a.agent;
  }
  // Alone, each agent ends far from theta_o: at least 10 x the network's error.
  const double network = fd.curve.back().sq_error;
  for (int k : {0, 5, 11}) {
    const auto alone = sim::run_alone(sc, cfg, run, k);
    ASSERT_FALSE(alone.diverged) << alone.error;
    EXPECT_GT((alone.final_theta.front() - sc.theta_o).squaredNorm(), 10 * network) << "agent " << k;
    // It heads where its own regularised problem's solution is (C_k's pseudo-inverse): within 1e-4
    // after 60 epochs (1e-8 after the preset's 100), against an O(1) distance to theta_o.
    const auto own = core::solve_saddle_point_pinv(
        core::local_estimates(*sc.agents[static_cast<std::size_t>(k)].data, cfg.algorithm.U), cfg.algorithm.eta,
        sc.problem.theta_prior);
    EXPECT_LT((alone.final_theta.front() - own.theta).norm(), 1e-4 * own.theta.norm()) << "agent " << k;
  }
}

TEST(Simulator, ALoneRunThatDivergesIsRunAgainWithHalfTheStep) {
  // Another ring (90 states, 15 tiles, 10 agents, seed 77): agent 0 alone diverges with the
  // curvature-scaled steps (its problem is only marginally stable), and converges with half.
  auto cfg = config::load_config(kConfigDir + "/mdp-regions.yaml");
  cfg.swarm.agents = 10;
  cfg.swarm.seed = 77;
  cfg.topology.radius = 0.5;
  cfg.scenario.auv.samples = 600;
  cfg.scenario.mdp.states = 90;
  cfg.scenario.mdp.features = 15;
  cfg.scenario.mdp.regions = 5;
  const auto sc = problem::build_scenario(cfg);
  const auto run = run_named(cfg, "fast_diffusion");
  const double first = problem::alone_step_scale(sc, 0, cfg.algorithm.U);
  double used = 0.0;
  const auto alone = sim::run_alone(sc, cfg, run, 0, {}, &used);
  EXPECT_FALSE(alone.diverged) << alone.error;
  EXPECT_DOUBLE_EQ(used, first * 0.5) << "one halving: the first attempt diverged, the second did not";
}

TEST(Simulator, AFiniteMdpWhoseDataMissesFeaturesIsRefusedWithTheStatesNobodyVisits) {
  auto cfg = config::load_config(kConfigDir + "/mdp-regions.yaml");
  cfg.swarm.agents = 3;  // regions 3..5 have no agent
  cfg.topology.radius = 1.5;
  try {
    problem::build_scenario(cfg);
    FAIL() << "built";
  } catch (const core::InvalidArgument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("scenario finite_mdp is not identifiable from the network's data"), std::string::npos) << m;
    EXPECT_NE(m.find("states no agent visits"), std::string::npos) << m;
  }
}

TEST(Simulator, SameSeedSameBitsDifferentSeedDifferentBits) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = 20;
  const auto run = run_named(cfg, "fast_diffusion");
  const auto a = sim::run_simulation(problem::build_scenario(cfg), cfg, run, 0);
  const auto b = sim::run_simulation(problem::build_scenario(cfg), cfg, run, 0);
  cfg.swarm.seed += 1;
  const auto c = sim::run_simulation(problem::build_scenario(cfg), cfg, run, 0);
  for (std::size_t k = 0; k < a.final_theta.size(); ++k) {
    for (int m = 0; m < 3; ++m) {
      EXPECT_EQ(std::memcmp(&a.final_theta[k](m), &b.final_theta[k](m), sizeof(double)), 0);
      EXPECT_NE(a.final_theta[k](m), c.final_theta[k](m));
    }
  }
}

TEST(Simulator, TopologySeedChoosesTheGraphAloneAndDefaultsToTheSwarmSeed) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  const auto base = problem::build_network(cfg);
  cfg.topology.seed = cfg.swarm.seed;  // explicit default: the same graph
  EXPECT_EQ(problem::build_network(cfg).graph.neighbours, base.graph.neighbours);
  EXPECT_EQ(problem::build_network(cfg).graph.positions, base.graph.positions);
  cfg.topology.seed = cfg.swarm.seed + 1;  // another graph ...
  EXPECT_NE(problem::build_network(cfg).graph.positions, base.graph.positions);
  // ... while swarm.seed alone still decides the data: same transitions with either graph.
  cfg.algorithm.epochs = 1;
  const auto a = problem::build_scenario(cfg);
  cfg.topology.seed.reset();
  const auto b = problem::build_scenario(cfg);
  ASSERT_EQ(a.raw.size(), b.raw.size());
  for (std::size_t k = 0; k < a.raw.size(); ++k) EXPECT_EQ(a.raw[k].rewards, b.raw[k].rewards) << "agent " << k;
}

TEST(Simulator, TopologyErrorsAreOneLine) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.topology.radius = 0.01;
  cfg.topology.max_attempts = 3;
  try {
    problem::build_scenario(cfg);
    FAIL();
  } catch (const core::TopologyError& e) {
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("in 3 attempts"), std::string::npos) << e.what();
  }
}

TEST(SimCli, MdpRegionsPresetWritesTheLoneAgentTableAndFigure) {
  const fs::path out = fs::temp_directory_path() / ("fdpe-sim-mdp-" + std::to_string(getpid()));
  fs::remove_all(out);
  test::Process p({FDPE_SIM_BIN, "--config", kConfigDir + "/mdp-regions.yaml", "--out", out.string(), "--epochs", "30",
                   "--no-progress"},
                  out.string() + ".out", out.string() + ".err");
  ASSERT_EQ(p.wait(300), 0) << p.err();
  for (const char* f : {"figure1.png", "alone.png", "alone.csv", "summary.json", "dataset/features.csv"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  EXPECT_NE(p.out().find("each agent alone"), std::string::npos) << p.out();
  std::ifstream csv(out / "alone.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line.rfind("agent,states_seen,features_seen,rank_C,", 0), 0u) << line;
  int rows = 0, ill_posed = 0;
  while (std::getline(csv, line)) {
    ++rows;
    std::vector<std::string> cols;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cols.push_back(c);
    ASSERT_EQ(cols.size(), 13u) << line;
    ill_posed += cols[6] == "false" ? 1 : 0;  // well_posed
    EXPECT_EQ(cols[9], "false") << "agent " << cols[0] << " diverged alone";
  }
  EXPECT_EQ(rows, 12);
  EXPECT_EQ(ill_posed, 12);
  std::ifstream sj(out / "summary.json");
  const auto summary = nlohmann::json::parse(sj);
  EXPECT_EQ(summary["scenario"], "finite_mdp");
  EXPECT_EQ(summary["extra"]["alone"].size(), 12u);
  EXPECT_LT(summary["finite_mdp"]["bellman_residual"].get<double>(), 1e-12);
  fs::remove_all(out);
  fs::remove(out.string() + ".out");
  fs::remove(out.string() + ".err");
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

// ---- the presets' bits ------------------------------------------------------------------------

namespace {
struct RecordedBits {
  std::string preset;  // config/<preset>.yaml
  std::string sha256;  // of its final_theta.csv, lowercase hex
};

/// The "<sha256>  <preset>" lines of tests/data/preset-final-theta.sha256 ('#' lines are comments).
std::vector<RecordedBits> recorded_bits() {
  std::ifstream in(FDPE_PRESET_BITS_FILE);
  if (!in) throw std::runtime_error(std::string("cannot read ") + FDPE_PRESET_BITS_FILE);
  std::vector<RecordedBits> out;
  int n = 0;
  for (std::string line; std::getline(in, line);) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    RecordedBits r;
    std::string rest;
    if (!(ss >> r.sha256 >> r.preset) || (ss >> rest) || r.sha256.size() != 64 ||
        r.sha256.find_first_not_of("0123456789abcdef") != std::string::npos)
      throw std::runtime_error(std::string(FDPE_PRESET_BITS_FILE) + ":" + std::to_string(n) +
                               ": not \"<sha256>  <preset>\": " + line);
    out.push_back(r);
  }
  return out;
}

/// SHA-256 of a file's bytes, lowercase hex.
std::string sha256_of_file(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot read " + path.string());
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), md, &len, EVP_sha256(), nullptr) != 1)
    throw std::runtime_error("SHA-256 failed (OpenSSL EVP)");
  static const char* kHex = "0123456789abcdef";
  std::string hex;
  for (unsigned int i = 0; i < len; ++i) {
    hex += kHex[md[i] >> 4];
    hex += kHex[md[i] & 0xf];
  }
  return hex;
}
}  // namespace

TEST(Presets, FinalThetaIsByteIdenticalToTheRecordedBits) {
  // Each preset's final_theta.csv (decimal and hex columns of every agent's theta, every run), as
  // the fdpe-sim executable writes it, has the SHA-256 recorded in tests/data/: a refactoring that
  // changes one bit of any preset's results fails here. auv-paper diverges by design (exit 4).
  const auto recorded = recorded_bits();
  ASSERT_FALSE(recorded.empty()) << FDPE_PRESET_BITS_FILE << " lists no preset";
  const test::TempDir tmp("fdpe-preset-bits");
  for (const auto& r : recorded) {
    const fs::path out = tmp / r.preset;
    test::Process p({FDPE_SIM_BIN, "--config", kConfigDir + "/" + r.preset + ".yaml", "--out", out.string(),
                     "--no-progress"},
                    out.string() + ".out", out.string() + ".err");
    const int code = p.wait(120);
    if (code != 0 && code != 4) {
      ADD_FAILURE() << "preset " << r.preset << ": fdpe-sim exited " << code << "\n" << p.err();
      continue;
    }
    const std::string actual = sha256_of_file(out / "final_theta.csv");
    EXPECT_EQ(actual, r.sha256)
        << "preset " << r.preset << " (config/" << r.preset << ".yaml): final_theta.csv has SHA-256 " << actual
        << ", recorded " << r.sha256 << " in " << FDPE_PRESET_BITS_FILE << ".\n"
        << "The simulator's results changed. If that is intended (a change of the maths, the data or the\n"
        << "preset, not a refactoring), record the new bits with `scripts/record-preset-bits.sh <build dir>`\n"
        << "and say why in the commit; otherwise find the commit that changed them (FDPE_KEEP_TEST_OUTPUT=1\n"
        << "keeps this run's output in " << tmp.path().string() << " for a look at the hex columns).";
  }
}

namespace {
config::Config auto_small(int epochs) {
  config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.epochs = epochs;
  for (auto& r : cfg.algorithm.runs)
    if (r.kind == core::AlgorithmKind::kFastDiffusion) {
      r.auto_steps = true;
      r.steps = core::StepSchedule{};
    }
  return cfg;
}
}  // namespace

TEST(SimAutoSteps, TheStepsComeFromTheSmallestEdgeOfAnyAgentAndConverge) {
  const config::Config cfg = auto_small(1500);
  const problem::Scenario sc = problem::build_scenario(cfg);
  ASSERT_TRUE(sc.step_edges.has_value());
  // The network's edges: the minimum over every agent's own, nothing else.
  core::BlockSteps want{INFINITY, INFINITY};
  int theta_from = -1, omega_from = -1;
  for (int k = 0; k < sc.K(); ++k) {
    const auto e = core::local_step_edges(*sc.agents[static_cast<std::size_t>(k)].data, sc.problem, sc.J());
    if (e.theta < want.theta) theta_from = k;
    if (e.omega < want.omega) omega_from = k;
    want = core::min(want, e);
  }
  EXPECT_EQ(sc.step_edges->theta, want.theta);
  EXPECT_EQ(sc.step_edges->omega, want.omega);
  EXPECT_GE(theta_from, 0);
  EXPECT_GE(omega_from, 0);
  const auto r = sim::run_simulation(sc, cfg, run_named(cfg, "fast_diffusion"), 0);
  ASSERT_FALSE(r.diverged) << r.error;
  EXPECT_TRUE(r.auto_steps);
  EXPECT_EQ(r.steps.mu_theta, core::kThetaFraction * want.theta / cfg.q());
  EXPECT_EQ(r.steps.mu_omega, core::kOmegaFraction * want.omega / cfg.q());
  // Linear convergence to theta_emp: from about 70 at epoch 0 to below 1e-9 (measured 1e-10 at
  // epoch 1413, docs/benchmarks.md).
  EXPECT_GT(r.curve.front().sq_emp_error, 10.0);
  EXPECT_LT(r.curve.back().sq_emp_error, 1e-9);
}

TEST(SimAutoSteps, OnTheFiniteMdpPresetAutoConvergesAndLoneAgentsUseTheirOwnEdges) {
  config::Config cfg = config::load_config(kConfigDir + "/mdp-regions.yaml");
  cfg.algorithm.epochs = 120;
  config::RunConfig run = run_named(cfg, "fast_diffusion");
  run.auto_steps = true;
  run.steps = core::StepSchedule{};
  cfg.algorithm.runs = {run};
  const problem::Scenario sc = problem::build_scenario(cfg);
  const auto r = sim::run_simulation(sc, cfg, run, 0);
  ASSERT_FALSE(r.diverged) << r.error;
  EXPECT_LT(r.curve.back().sq_emp_error, 1e-8 * r.curve.front().sq_emp_error);
  double scale = 0.0;
  const auto alone = sim::run_alone(sc, cfg, run, 0, {}, &scale);
  const auto own = core::local_step_edges(*sc.agents[0].data, sc.problem, sc.J());
  EXPECT_EQ(alone.steps.mu_theta, core::kThetaFraction * own.theta / cfg.q() * scale);
  EXPECT_TRUE(alone.auto_steps);
}

TEST(SimAutoSteps, RunsWithoutAutoDoNotPayForTheEdges) {
  const config::Config cfg = config::load_config(kConfigDir + "/small.yaml");
  EXPECT_FALSE(problem::build_scenario(cfg).step_edges.has_value());
  // An auto run's algorithm cannot be built before the agents agreed on the edges.
  const config::Config ac = auto_small(1);
  const problem::Scenario sc = problem::build_scenario(ac);
  const auto factory = problem::algorithm_factory(ac, {run_named(ac, "fast_diffusion")}, 0, sc.agents[0].data, sc.problem, sc.net);
  EXPECT_THROW(factory(0, {}), core::InvalidArgument);
  EXPECT_NE(factory(0, problem::agreement_of(*sc.step_edges)), nullptr);
  EXPECT_EQ(problem::agreement_rounds(ac, sc.net), sc.net.graph.diameter());
  EXPECT_EQ(problem::agreement_rounds(cfg, sc.net), 0);
}

// ---- the stopping rule (algorithm.tolerance) -------------------------------------------------

TEST(StoppingRule, AStoppedRunIsTheSameRunCutAtItsStoppingEpochBitForBit) {
  // The votes ride in extra entries of the vectors and change nothing of the maths: a run that
  // stopped at epoch E equals, bit for bit, the same run without tolerance for E epochs.
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.algorithm.runs.resize(1);
  cfg.algorithm.tolerance = 1e-4;
  const auto sc = problem::build_scenario(cfg);
  const auto stopped = sim::run_simulation(sc, cfg, cfg.algorithm.runs[0], 0);
  ASSERT_GT(stopped.stopped_epoch, 1);
  ASSERT_LT(stopped.stopped_epoch, cfg.algorithm.epochs);
  EXPECT_EQ(stopped.curve.back().epoch, stopped.stopped_epoch);
  EXPECT_LE(stopped.last_change, 1e-4);
  EXPECT_LE(stopped.last_agree, 1e-4);
  auto cut = cfg;
  cut.algorithm.tolerance = 0;
  cut.algorithm.epochs = stopped.stopped_epoch;
  const auto plain = sim::run_simulation(sc, cut, cut.algorithm.runs[0], 0);
  ASSERT_EQ(plain.final_theta.size(), stopped.final_theta.size());
  for (std::size_t k = 0; k < plain.final_theta.size(); ++k)
    for (Eigen::Index i = 0; i < plain.final_theta[k].size(); ++i)
      EXPECT_EQ(std::memcmp(&plain.final_theta[k](i), &stopped.final_theta[k](i), sizeof(double)), 0) << k;
  // The vote before the deciding one did not stop it: its values were above the tolerance at the
  // epoch before (the curve of the cut run, one epoch shorter, ends with a larger change).
  auto tiny = cfg;
  tiny.algorithm.tolerance = 1e-300;  // never met: the votes run to the cap and stop nothing
  tiny.algorithm.epochs = 50;
  cut.algorithm.epochs = 50;
  const auto voted = sim::run_simulation(sc, tiny, tiny.algorithm.runs[0], 0);
  const auto unvoted = sim::run_simulation(sc, cut, cut.algorithm.runs[0], 0);
  EXPECT_EQ(voted.stopped_epoch, -1);
  for (std::size_t k = 0; k < voted.final_theta.size(); ++k)
    EXPECT_EQ(std::memcmp(voted.final_theta[k].data(), unvoted.final_theta[k].data(), 3 * sizeof(double)), 0);
}

TEST(StoppingRule, ASingleAgentDecidesAloneAtTheEpochEndItMeetsTheTolerance) {
  auto cfg = config::load_config(kConfigDir + "/small.yaml");
  cfg.swarm.agents = 1;
  cfg.algorithm.runs.resize(1);
  cfg.algorithm.tolerance = 1e-4;
  cfg.algorithm.q = 0.003;  // an agent alone has its own (larger) curvature
  const auto sc = problem::build_scenario(cfg);
  ASSERT_EQ(sc.net.graph.diameter(), 0);
  const auto r = sim::run_simulation(sc, cfg, cfg.algorithm.runs[0], 0);
  ASSERT_GT(r.stopped_epoch, 1);
  EXPECT_LE(r.last_change, 1e-4);
  // It stopped at the first epoch end whose change met the tolerance: one epoch less did not.
  auto cut = cfg;
  cut.algorithm.tolerance = 0;
  cut.algorithm.epochs = r.stopped_epoch - 1;
  const auto before = sim::run_simulation(sc, cut, cut.algorithm.runs[0], 0);
  cut.algorithm.epochs = r.stopped_epoch - 2;
  const auto before2 = sim::run_simulation(sc, cut, cut.algorithm.runs[0], 0);
  const double change = (before.final_theta[0] - before2.final_theta[0]).norm() / before.final_theta[0].norm();
  EXPECT_GT(change, 1e-4);
}
