// scenario.kind dataset (problem/dataset.hpp, core/features.hpp, core/importance.hpp,
// core/logged.hpp): the feature maps, the importance weights in log space, episode ends, the CSV
// and HDF5 readers with their one-line refusals, the digest, ragged minibatches, and the round
// trip of fdpe-sim's own export back through kind: dataset with the same bits.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/features.hpp"
#include "fdpe/core/importance.hpp"
#include "fdpe/core/logged.hpp"
#include "fdpe/core/step_rule.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/sim/simulator.hpp"
#include "../support/temp_dir.hpp"

namespace fs = std::filesystem;
using namespace fdpe;
using fdpe::test::TempDir;

namespace {

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
}

std::string g17(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// The message of the DatasetError that f throws (fails the test when it throws nothing else).
template <typename F>
std::string dataset_error(F f) {
  try {
    f();
  } catch (const problem::DatasetError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no DatasetError";
  return "";
}

/// A dataset config: `scenario_body` is the YAML of scenario.dataset (indented 4), `features`
/// the flow mapping of scenario.features; the file is written into `dir`.
config::Config dataset_config(const fs::path& dir, const std::string& dataset_body, const std::string& features,
                              int agents = 1, int iterations = 2, const std::string& extra = "") {
  const std::string text = "swarm: {agents: " + std::to_string(agents) +
                           ", seed: 7}\n"
                           "topology: {kind: random_geometric, radius: 2.0}\n"
                           "scenario:\n  kind: dataset\n  features: " +
                           features + "\n  dataset:\n" + dataset_body + "algorithm:\n  epochs: 3\n  iterations: " +
                           std::to_string(iterations) + "\n" + extra;
  write_text(dir / "cfg.yaml", text);
  return config::load_config((dir / "cfg.yaml").string());
}

const char* kCsvColumns =
    "    path: log.csv\n"
    "    state: [y, z]\n"
    "    action: [a]\n"
    "    next_state: [y2, z2]\n"
    "    reward: r\n"
    "    terminal: done\n"
    "    truncated: cut\n"
    "    behaviour_prob: mu\n"
    "    target_prob: pi\n"
    "    gamma: 0.9\n";
const char* kCsvHeader = "y,z,a,r,y2,z2,done,cut,mu,pi\n";

}  // namespace

// ---- feature maps ----------------------------------------------------------------------------

TEST(Features, QuadraticOfTheAuvStateIsThePapersFeaturesBitForBit) {
  // x = [(y_d - y)^2, z^2, y z] with y_d = 0: (0 - y)^2 is y*y exactly.
  core::FeatureSpec s;
  s.kind = core::FeatureKind::kQuadratic;
  s.state_dim = 2;
  ASSERT_EQ(core::feature_dim(s, 512), 3);
  core::AuvParams prm;
  const core::LqrSolution lqr = core::solve_auv_lqr(prm);
  const core::RawDataset raw = core::generate_auv_dataset(prm, lqr, 2019, 4);
  const core::LocalDataset auv = core::auv_features(prm, lqr, raw, core::ImportanceMode::kOnPolicy);
  for (int n = 0; n < raw.size(); ++n) {
    double x[3];
    ASSERT_TRUE(core::compute_features(s, &raw.states[static_cast<std::size_t>(2 * n)], x));
    for (int i = 0; i < 3; ++i) EXPECT_TRUE(same_bits(x[i], auv.x[static_cast<std::size_t>(3 * n + i)])) << n << " " << i;
  }
  s.state_dim = 4;  // 4 squares and 6 cross products
  EXPECT_EQ(core::feature_dim(s, 512), 10);
}

TEST(Features, PolynomialHasEveryMonomialOnceInGradedLexicographicOrder) {
  core::FeatureSpec s;
  s.kind = core::FeatureKind::kPolynomial;
  s.state_dim = 3;
  s.degree = 3;
  s.bias = true;
  // 1 + C(3 + 3, 3) - 1 = 20 features.
  ASSERT_EQ(core::feature_dim(s, 512), 20);
  const auto mono = core::polynomial_monomials(3, 3);
  ASSERT_EQ(mono.size(), 19u);
  EXPECT_EQ(mono[0], (std::vector<int>{0}));
  EXPECT_EQ(mono[3], (std::vector<int>{0, 0}));
  EXPECT_EQ(mono[4], (std::vector<int>{0, 1}));
  EXPECT_EQ(mono.back(), (std::vector<int>{2, 2, 2}));
  const double st[3] = {1.5, -2.0, 0.25};
  std::vector<double> x(20);
  ASSERT_TRUE(core::compute_features(s, st, x.data()));
  EXPECT_EQ(x[0], 1.0);
  for (std::size_t m = 0; m < mono.size(); ++m) {
    double v = st[mono[m][0]];
    for (std::size_t q = 1; q < mono[m].size(); ++q) v *= st[mono[m][q]];
    EXPECT_TRUE(same_bits(x[m + 1], v)) << m;
  }
  s.state_dim = 10;
  s.degree = 5;  // C(15, 5) - 1 = 3002 > 512
  EXPECT_THROW(core::feature_dim(s, 512), core::InvalidArgument);
}

TEST(Features, RbfTilesAndOneHotFollowTheirGrids) {
  core::FeatureSpec r;
  r.kind = core::FeatureKind::kRbf;
  r.state_dim = 2;
  r.grid = {{-1.0, 1.0, 3}, {0.0, 2.0, 2}};  // centres (-1, 0, 1) x (0, 2), the last axis fastest
  r.width = 0.5;
  ASSERT_EQ(core::feature_dim(r, 512), 6);
  const double s[2] = {0.2, 0.5};
  double x[6];
  ASSERT_TRUE(core::compute_features(r, s, x));
  const double cy[3] = {-1.0, 0.0, 1.0}, cz[2] = {0.0, 2.0};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 2; ++j) {
      const double d2 = (0.2 - cy[i]) * (0.2 - cy[i]) + (0.5 - cz[j]) * (0.5 - cz[j]);
      EXPECT_NEAR(x[2 * i + j], std::exp(-d2 / (2 * 0.25)), 1e-15);
    }

  core::FeatureSpec t;
  t.kind = core::FeatureKind::kTiles;
  t.state_dim = 2;
  t.grid = {{0.0, 1.0, 4}, {-1.0, 1.0, 2}};
  ASSERT_EQ(core::feature_dim(t, 512), 8);
  auto cell = [&](double a, double b) {
    const double st[2] = {a, b};
    double xt[8];
    EXPECT_TRUE(core::compute_features(t, st, xt));
    int hot = -1, count = 0;
    for (int m = 0; m < 8; ++m)
      if (xt[m] != 0.0) hot = m, ++count;
    EXPECT_EQ(count, 1);
    return hot;
  };
  EXPECT_EQ(cell(0.3, 0.5), 1 * 2 + 1);
  EXPECT_EQ(cell(-5.0, -5.0), 0);    // below low: the first cell
  EXPECT_EQ(cell(1.0, 1.0), 3 * 2 + 1);  // at high: the last cell

  core::FeatureSpec o;
  o.kind = core::FeatureKind::kOneHot;
  o.state_dim = 1;
  o.states = 5;
  double xo[5];
  const double three = 3.0, half = 2.5, out = 5.0;
  ASSERT_TRUE(core::compute_features(o, &three, xo));
  EXPECT_EQ(xo[3], 1.0);
  EXPECT_EQ(xo[0] + xo[1] + xo[2] + xo[4], 0.0);
  EXPECT_FALSE(core::compute_features(o, &half, xo));
  EXPECT_FALSE(core::compute_features(o, &out, xo));
}

// ---- importance weights ----------------------------------------------------------------------

TEST(Importance, LinearGaussianLogDensityIsTheNormalsAndADeterministicTargetIsRefused) {
  core::TargetPolicy p;
  p.kind = core::TargetPolicy::Kind::kLinearGaussian;
  p.gain = Eigen::MatrixXd(2, 1);
  p.gain << 2.0, -1.0;
  p.offset = Eigen::Vector2d(0.5, 0.0);
  p.covariance.resize(2, 2);
  p.covariance << 0.5, 0.1, 0.1, 0.3;
  const core::TargetLogDensity lp(p, 1, 2);
  const double s = 0.7, a[2] = {1.0, -0.4};
  bool ok = false;
  const Eigen::Vector2d m = p.gain * s + p.offset, d = Eigen::Vector2d(a[0], a[1]) - m;
  const double want = -0.5 * d.dot(p.covariance.inverse() * d) - std::log(2 * M_PI) - 0.5 * std::log(p.covariance.determinant());
  EXPECT_NEAR(lp(&s, a, &ok), want, 1e-13);
  EXPECT_TRUE(ok);
  p.covariance.setZero();
  try {
    core::TargetLogDensity bad(p, 1, 2);
    ADD_FAILURE() << "a zero covariance was accepted";
  } catch (const core::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("deterministic target over continuous actions"), std::string::npos) << e.what();
  }
}

TEST(Importance, WeightsAreRatiosInLogSpaceAndBadProbabilitiesAreRefusedWithTheSample) {
  auto log_of = [](std::vector<double> mu, std::vector<double> pi) {
    core::LoggedData d;
    d.state_dim = 1;
    const std::size_t N = mu.size();
    d.states.assign(N, 0.0);
    d.next_states.assign(N, 1.0);
    d.rewards.assign(N, 1.0);
    d.behaviour_prob = std::move(mu);
    d.target_prob = std::move(pi);
    return d;
  };
  core::LogConversion c;
  c.features.kind = core::FeatureKind::kOneHot;
  c.features.states = 2;
  c.gamma = 0.5;
  core::ImportanceDiagnostics diag;
  core::LogSummary sum;
  const core::LocalDataset ok = core::to_local_dataset(log_of({0.5, 0.25, 0.8}, {0.25, 0.0, 0.8}), c, &diag, &sum);
  EXPECT_TRUE(same_bits(ok.xi[0], std::exp(std::log(0.25) - std::log(0.5))));
  EXPECT_EQ(ok.xi[1], 0.0);  // pi = 0 is valid: the transition weighs nothing
  EXPECT_EQ(ok.xi[2], 1.0);
  EXPECT_EQ(sum.zero_weight, 1u);
  // ESS = (sum xi)^2 / sum xi^2
  EXPECT_NEAR(diag.effective_sample_size, (0.5 + 1.0) * (0.5 + 1.0) / (0.25 + 1.0), 1e-12);

  auto refusal = [&](std::vector<double> mu, std::vector<double> pi, bool discrete = true) {
    c.discrete_actions = discrete;
    try {
      core::to_local_dataset(log_of(std::move(mu), std::move(pi)), c);
    } catch (const core::SampleError& e) {
      return std::to_string(e.sample()) + " " + e.field() + ": " + e.what();
    }
    return std::string("accepted");
  };
  EXPECT_EQ(refusal({0.5, -0.1}, {0.5, 0.5}), "1 behaviour_prob: must be > 0 (got -0.1)");
  EXPECT_EQ(refusal({0.5, 0.0}, {0.5, 0.3}),
            "1 behaviour_prob: is 0 where the target's probability is 0.3 > 0: the behaviour could not "
            "have taken this action, and the ratio pi/mu is infinite");
  EXPECT_EQ(refusal({0.5, 0.0}, {0.5, 0.0}), "1 behaviour_prob: must be > 0 (got 0)");
  EXPECT_EQ(refusal({0.5, NAN}, {0.5, 0.5}), "1 behaviour_prob: is not a finite number (got nan)");
  EXPECT_EQ(refusal({1.5, 0.5}, {0.5, 0.5}),
            "0 behaviour_prob: is a probability above 1 (got 1.5); if the actions are continuous and these are "
            "densities, set scenario.dataset.actions: continuous");
  EXPECT_EQ(refusal({0.5, 0.5}, {0.5, 1.25}).substr(0, 44), "1 target_prob: is a probability above 1 (got");
  EXPECT_EQ(refusal({1.5, 0.5}, {0.5, 2.0}, false), "accepted");  // densities of continuous actions
}

TEST(Episodes, ATerminalTransitionDoesNotBootstrapAndATruncatedOneDoes) {
  core::LoggedData d;
  d.state_dim = 1;
  d.states = {0, 1, 0};
  d.next_states = {1, 2, 1};  // 2 is no state of the one-hot map: fine on a terminal step
  d.rewards = {0.0, 1.0, 0.0};
  d.terminal = {0, 1, 0};
  d.truncated = {0, 0, 1};
  core::LogConversion c;
  c.features.kind = core::FeatureKind::kOneHot;
  c.features.states = 2;
  c.gamma = 0.9;
  c.weights = core::WeightSource::kOnPolicy;
  core::LogSummary sum;
  const core::LocalDataset l = core::to_local_dataset(std::move(d), c, nullptr, &sum);
  EXPECT_EQ(sum.terminal, 1u);
  EXPECT_EQ(sum.truncated, 1u);
  // x' = 0 on the terminal step: d = x - gamma * 0 = x exactly.
  EXPECT_EQ(l.x_next[2], 0.0);
  EXPECT_EQ(l.x_next[3], 0.0);
  EXPECT_EQ(l.d[2], 0.0);
  EXPECT_EQ(l.d[3], 1.0);
  // The truncated step bootstraps from s' = 1.
  EXPECT_EQ(l.x_next[4], 0.0);
  EXPECT_EQ(l.x_next[5], 1.0);
  EXPECT_TRUE(same_bits(l.d[5], -0.9));

  // A terminal-free chain 0 -> 1 -> end: the TD fixed point of one-hot features is v_pi.
  // V(1) = 1 (terminal reward), V(0) = 0 + 0.9 * V(1).
  core::LoggedData e;
  e.state_dim = 1;
  e.states = {0, 1};
  e.next_states = {1, 7};
  e.rewards = {0.0, 1.0};
  e.terminal = {0, 1};
  const core::LocalDataset le = core::to_local_dataset(std::move(e), c);
  core::Estimates est = core::local_estimates(le, core::Regulariser::kIdentity);
  const core::SaddlePoint sp = core::solve_saddle_point(est, 1e-12, Eigen::VectorXd::Zero(2));
  EXPECT_NEAR(sp.theta(1), 1.0, 1e-9);
  EXPECT_NEAR(sp.theta(0), 0.9, 1e-9);
}

// ---- the CSV reader --------------------------------------------------------------------------

TEST(CsvLog, DoublesWrittenWithSeventeenDigitsReadBackToTheSameBitsInAnyChunking) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1e3, 1e3);
  std::vector<double> values = {0.1, -0.0, 5e-324, 1.7976931348623157e308, -2.2250738585072014e-308, 1.0 / 3.0};
  while (values.size() < 400) values.push_back(u(rng) * std::pow(10.0, static_cast<int>(rng() % 40) - 20));
  std::string text = kCsvHeader;
  const std::size_t rows = values.size() / 4;
  for (std::size_t i = 0; i < rows; ++i)
    text += g17(values[4 * i]) + "," + g17(values[4 * i + 1]) + ",1," + g17(values[4 * i + 2]) + "," +
            g17(values[4 * i + 3]) + ",0,False,true,0.5,0.5\r\n";
  problem::CsvLayout L;
  L.state = {"y", "z"};
  L.action = {"a"};
  L.next_state = {"y2", "z2"};
  L.reward = "r";
  L.terminal = "done";
  L.truncated = "cut";
  L.behaviour_prob = "mu";
  L.target_prob = "pi";
  for (std::size_t chunk : {std::size_t{1}, std::size_t{7}, text.size()}) {
    problem::CsvLogParser p(L, "mem.csv");
    for (std::size_t at = 0; at < text.size(); at += chunk) p.feed(text.data() + at, std::min(chunk, text.size() - at));
    const problem::AgentLog log = p.finish();
    ASSERT_EQ(log.data.size(), rows);
    for (std::size_t i = 0; i < rows; ++i) {
      EXPECT_TRUE(same_bits(log.data.states[2 * i], values[4 * i])) << i;
      EXPECT_TRUE(same_bits(log.data.states[2 * i + 1], values[4 * i + 1])) << i;
      EXPECT_TRUE(same_bits(log.data.rewards[i], values[4 * i + 2])) << i;
      EXPECT_TRUE(same_bits(log.data.next_states[2 * i], values[4 * i + 3])) << i;
      EXPECT_EQ(log.data.terminal[i], 0);
      EXPECT_EQ(log.data.truncated[i], 1);
    }
    EXPECT_EQ(log.origin.where(2), "mem.csv:4");
  }
}

TEST(CsvLog, BadFilesAreRefusedWithTheFileTheLineAndTheColumn) {
  TempDir dir("fdpe-csv");
  const config::Config cfg = dataset_config(dir.path(), kCsvColumns, "{kind: quadratic}");
  const std::string f = (dir / "log.csv").string();
  auto error_for = [&](const std::string& content) {
    write_text(f, content);
    return dataset_error([&] { problem::load_agent_log(cfg, 0); });
  };
  const std::string row = "0.5,1,0,1,0.6,1.1,0,0,0.5,0.5\n";
  EXPECT_EQ(error_for(""), f + ": is empty (no header line, no rows)");
  EXPECT_EQ(error_for(kCsvHeader), f + ": has a header but no rows");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "0.5,1,0,1,0.6\n"),
            f + ":3: has 5 fields, the header 10 (a ragged row)");
  EXPECT_EQ(error_for("y,z,a,r,y2,z2,done,cut,mu\n" + row),
            f + ":1: no column 'pi' (scenario.dataset.target_prob); the header has: y, z, a, r, y2, z2, done, cut, mu");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "0.5,1,0,abc,0.6,1.1,0,0,0.5,0.5\n"),
            f + ":3: column r: is not a number (got 'abc')");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + "0.5,nan,0,1,0.6,1.1,0,0,0.5,0.5\n"),
            f + ":2: column y,z: is not a finite number (got nan)");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "0.5,1,0,1,0.6,1.1,0,0,0,0.5\n"),
            f + ":3: column mu: is 0 where the target's probability is 0.5 > 0: the behaviour could not have taken this "
                "action, and the ratio pi/mu is infinite");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + "0.5,1,0,1,0.6,1.1,0,0,1.5,0.5\n"),
            f + ":2: column mu: is a probability above 1 (got 1.5); if the actions are continuous and these are "
                "densities, set scenario.dataset.actions: continuous");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + "0.5,1,0,1,0.6,1.1,maybe,0,0.5,0.5\n"),
            f + ":2: column done: is not a flag (0/1 or true/false; got 'maybe')");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + "+-0.5,1,0,1,0.6,1.1,0,0,0.5,0.5\n"),
            f + ":2: column y: is not a number (got '+-0.5')");
  // Finite values whose features or products overflow name their row too (found by fuzz_csv_log).
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "1e200,1,0,1,0.6,1.1,0,0,0.5,0.5\n"),
            f + ":3: column y,z: gives a feature that overflows (inf)");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "1e100,1,0,1,0.6,1.1,0,0,0.5,0.5\n"),
            f + ":3: column y,z: gives features too large for the estimate (largest |x| 1e+200, |x - gamma x'| "
                "1e+200, xi 1): their products overflow");
  EXPECT_EQ(error_for(std::string(kCsvHeader) + row + "0.5,1,0,1e300,0.6,1.1,0,0,1e-200,1\n"),
            f + ":3: column r: times its importance weight overflows (reward 1e+300, xi 1e+200, largest |x| 1)");
  std::filesystem::remove(f);
  EXPECT_EQ(dataset_error([&] { problem::load_agent_log(cfg, 0); }),
            f + ": cannot read the dataset file (No such file or directory)");
}

TEST(CsvLog, AFleetFileGivesEachAgentItsRowsAndAPerAgentFileMustBeItsAgents) {
  TempDir dir("fdpe-fleet");
  const std::string body = std::string(kCsvColumns).replace(std::string(kCsvColumns).find("log.csv"), 7, "fleet.csv") +
                           "    agent_column: robot\n";
  const config::Config cfg = dataset_config(dir.path(), body, "{kind: quadratic}", 3);
  std::string text = "robot,y,z,a,r,y2,z2,done,cut,mu,pi\n";
  for (int i = 0; i < 9; ++i)
    text += std::to_string(i % 3) + "," + std::to_string(i) + ",1,0,1,0.5,0.5,0,0,0.5,0.5\n";
  write_text(dir / "fleet.csv", text);
  const problem::AgentLog one = problem::read_agent_log(cfg, 1);
  ASSERT_EQ(one.data.size(), 3u);
  EXPECT_EQ(one.data.states[0], 1.0);
  EXPECT_EQ(one.data.states[2], 4.0);
  EXPECT_EQ(one.origin.where(1), (dir / "fleet.csv").string() + ":6");
  // A per-agent file whose agent column names another agent is refused.
  const std::string per = std::string(kCsvColumns).replace(std::string(kCsvColumns).find("log.csv"), 7, "a-{id}.csv") +
                          "    agent_column: robot\n";
  const config::Config pc = dataset_config(dir.path(), per, "{kind: quadratic}", 3);
  write_text(dir / "a-2.csv", "robot,y,z,a,r,y2,z2,done,cut,mu,pi\n2,1,1,0,1,0.5,0.5,0,0,0.5,0.5\n1,1,1,0,1,0.5,0.5,0,0,0.5,0.5\n");
  EXPECT_EQ(dataset_error([&] { problem::read_agent_log(pc, 2); }),
            (dir / "a-2.csv").string() + ":3: column robot: names agent 1, but this is agent 2's file");
  write_text(dir / "fleet.csv", "robot,y,z,a,r,y2,z2,done,cut,mu,pi\n0,1,1,0,1,0.5,0.5,0,0,0.5,0.5\n");
  EXPECT_EQ(dataset_error([&] { problem::read_agent_log(cfg, 2); }),
            (dir / "fleet.csv").string() + ": has no rows of agent 2 (column robot; 1 rows of other agents)");
}

TEST(CsvLog, TheDigestIsTheDataNotTheFileAndChangesWithAnyValue) {
  TempDir dir("fdpe-digest");
  const config::Config cfg = dataset_config(dir.path(), kCsvColumns, "{kind: quadratic}");
  write_text(dir / "log.csv", std::string(kCsvHeader) + "0.5,1,0,1,0.6,1.1,0,0,0.5,0.5\n");
  const std::string a = problem::load_agent_log(cfg, 0).digest;
  // Another spelling of the same numbers (and a quoted header, CRLF): the same data.
  write_text(dir / "log.csv", "\"y\",z,a,r,y2,z2,done,cut,mu,pi\r\n5e-1, 1.0,0,1,0.60,1.1,false,0,0.5,0.5\r\n\r\n");
  EXPECT_EQ(problem::load_agent_log(cfg, 0).digest, a);
  write_text(dir / "log.csv", std::string(kCsvHeader) + "0.5,1,0,1,0.6,1.1000000000000003,0,0,0.5,0.5\n");
  EXPECT_NE(problem::load_agent_log(cfg, 0).digest, a);
}

// ---- the HDF5 reader -------------------------------------------------------------------------

namespace {

struct Episode {
  std::vector<double> obs;  ///< (T + 1) x sd
  std::vector<long long> actions;
  std::vector<double> rewards;
  std::vector<std::uint8_t> term, trunc;
  std::vector<double> mu;  ///< T + 1 (the reset's info first) or T
};

void write_dataset(hid_t g, const char* name, hid_t file_type, hid_t mem_type, int rank, const hsize_t* dims, const void* data) {
  const hid_t space = H5Screate_simple(rank, dims, nullptr);
  const hid_t d = H5Dcreate2(g, name, file_type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  H5Dwrite(d, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
  H5Dclose(d);
  H5Sclose(space);
}

/// A Minari-layout file as h5py writes it: booleans as an enum over int8 {FALSE, TRUE}.
void write_minari(const fs::path& path, const std::vector<Episode>& eps, int sd) {
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t boolean = H5Tenum_create(H5T_NATIVE_INT8);
  const signed char no = 0, yes = 1;
  H5Tenum_insert(boolean, "FALSE", &no);
  H5Tenum_insert(boolean, "TRUE", &yes);
  for (std::size_t i = 0; i < eps.size(); ++i) {
    const Episode& e = eps[i];
    const hid_t g = H5Gcreate2(f, ("episode_" + std::to_string(i)).c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    const hsize_t T = e.rewards.size();
    const hsize_t od[2] = {e.obs.size() / static_cast<std::size_t>(sd), static_cast<hsize_t>(sd)};
    write_dataset(g, "observations", H5T_IEEE_F32LE, H5T_NATIVE_DOUBLE, 2, od, e.obs.data());  // float32, as gym often does
    write_dataset(g, "actions", H5T_STD_I64LE, H5T_NATIVE_LLONG, 1, &T, e.actions.data());
    write_dataset(g, "rewards", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &T, e.rewards.data());
    std::vector<signed char> term(e.term.begin(), e.term.end()), trunc(e.trunc.begin(), e.trunc.end());
    write_dataset(g, "terminations", boolean, boolean, 1, &T, term.data());
    write_dataset(g, "truncations", boolean, boolean, 1, &T, trunc.data());
    const hid_t infos = H5Gcreate2(g, "infos", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    const hsize_t n = e.mu.size();
    write_dataset(infos, "behaviour_prob", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &n, e.mu.data());
    H5Gclose(infos);
    H5Gclose(g);
  }
  H5Tclose(boolean);
  H5Fclose(f);
}

const char* kH5Columns =
    "    path: log-{id}.h5\n"
    "    state_dim: 1\n"
    "    action_dim: 1\n"
    "    behaviour_prob: behaviour_prob\n"
    "    gamma: 0.9\n"
    "    target_policy:\n"
    "      kind: tabular\n"
    "      probabilities: [[0.3, 0.7], [0.5, 0.5], [0.9, 0.1]]\n";

/// Episodes over states 0..2 with both ends of an episode, the 11th after the 2nd (name order
/// would put episode_10 first).
std::vector<Episode> some_episodes(int count) {
  std::vector<Episode> eps;
  for (int i = 0; i < count; ++i) {
    Episode e;
    const int T = 2 + i % 3;
    for (int t = 0; t <= T; ++t) e.obs.push_back((i + t) % 3);
    e.mu.push_back(std::nan(""));  // the reset's info
    for (int t = 0; t < T; ++t) {
      e.actions.push_back((i + t) % 2);
      e.rewards.push_back(0.25 * (i + t) + 0.1 * i);
      e.term.push_back(t == T - 1 && i % 2 == 0);
      e.trunc.push_back(t == T - 1 && i % 2 == 1);
      e.mu.push_back(0.4 + 0.1 * ((i + t) % 3));
    }
    eps.push_back(std::move(e));
  }
  return eps;
}

}  // namespace

TEST(Hdf5Log, MinariEpisodesReadInEpisodeOrderWithBooleanEnumsAndTheResetInfoSkipped) {
  TempDir dir("fdpe-h5");
  const config::Config cfg = dataset_config(dir.path(), kH5Columns, "{kind: one_hot, states: 3}");
  const auto eps = some_episodes(12);
  write_minari(dir / "log-0.h5", eps, 1);
  const problem::AgentLog log = problem::read_agent_log(cfg, 0);
  ASSERT_EQ(log.episodes, 12u);
  std::size_t n = 0;
  for (std::size_t i = 0; i < eps.size(); ++i) {
    const Episode& e = eps[i];
    for (std::size_t t = 0; t < e.rewards.size(); ++t, ++n) {
      ASSERT_LT(n, log.data.size());
      EXPECT_EQ(log.data.states[n], e.obs[t]) << i << " " << t;
      EXPECT_EQ(log.data.next_states[n], e.obs[t + 1]);
      EXPECT_EQ(log.data.actions[n], static_cast<double>(e.actions[t]));
      EXPECT_TRUE(same_bits(log.data.rewards[n], e.rewards[t]));
      EXPECT_EQ(log.data.terminal[n], e.term[t]);
      EXPECT_EQ(log.data.truncated[n], e.trunc[t]);
      EXPECT_TRUE(same_bits(log.data.behaviour_prob[n], e.mu[t + 1]));
    }
  }
  EXPECT_EQ(n, log.data.size());
  EXPECT_EQ(log.origin.where(log.origin.episodes[10].first + 1), (dir / "log-0.h5").string() + ": episode_10 step 1");
  // And converted: the tabular target's probability of each logged action, over mu.
  const problem::LoadedLog l = problem::load_agent_log(cfg, 0);
  EXPECT_TRUE(same_bits(l.data.xi[0], std::exp(std::log(0.3) - std::log(0.4))));  // s 0, a 0, mu 0.4
  EXPECT_EQ(l.summary.terminal, 6u);
  EXPECT_EQ(l.summary.truncated, 6u);
}

TEST(Hdf5Log, BadFilesAreRefusedWithTheEpisodeAndTheDatasetAndNeverCrashTheReader) {
  TempDir dir("fdpe-h5bad");
  const config::Config cfg = dataset_config(dir.path(), kH5Columns, "{kind: one_hot, states: 3}");
  const std::string f = (dir / "log-0.h5").string();
  auto eps = some_episodes(4);
  eps[2].obs.pop_back();
  write_minari(f, eps, 1);
  EXPECT_EQ(dataset_error([&] { problem::read_agent_log(cfg, 0); }),
            f + ": episode_2: observations has 4 rows for 4 rewards: the Minari layout stores T + 1 (the last is s' of the last step)");
  eps = some_episodes(4);
  eps[1].mu[2] = 0.0;
  write_minari(f, eps, 1);
  EXPECT_EQ(dataset_error([&] { problem::load_agent_log(cfg, 0); }),
            f + ": episode_1 step 1: column infos/behaviour_prob: is 0 where the target's probability is 0.9 > 0: the "
                "behaviour could not have taken this action, and the ratio pi/mu is infinite");
  write_text(f, "not an HDF5 file at all\n");
  EXPECT_EQ(dataset_error([&] { problem::read_agent_log(cfg, 0); }), f + ": is not an HDF5 file (or it is truncated)");

  // Truncated and corrupted copies of a good file: each is read or refused with the file named,
  // and none takes this process down (libhdf5 runs in a child).
  write_minari(f, some_episodes(6), 1);
  const std::string good = read_text(f);
  write_text(f, good.substr(0, good.size() / 2));
  EXPECT_EQ(dataset_error([&] { problem::read_agent_log(cfg, 0); }).rfind(f + ": ", 0), 0u);
  std::mt19937 rng(11);
  int refused = 0, read = 0;
  for (int trial = 0; trial < 40; ++trial) {
    std::string bad = good;
    for (int k = 0; k < 8; ++k) bad[rng() % std::min<std::size_t>(bad.size(), 4096)] = static_cast<char>(rng());
    write_text(f, bad);
    try {
      problem::load_agent_log(cfg, 0);
      ++read;
    } catch (const problem::DatasetError& e) {
      ++refused;
      EXPECT_EQ(std::string(e.what()).rfind(f, 0), 0u) << e.what();
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
    }
  }
  EXPECT_GT(refused, 0);
  EXPECT_EQ(read + refused, 40);
}

// ---- ragged minibatches -----------------------------------------------------------------------

TEST(RaggedMinibatches, JThatDividesNIsTheFixedMinibatchBitForBit) {
  // The AUV agent's N = 60 in minibatches of B = 2 (iterations 0), and as J = 30 minibatches (what
  // kind: dataset sets): the same bits, epoch after epoch.
  core::AuvParams prm;
  const core::LqrSolution lqr = core::solve_auv_lqr(prm);
  auto data = std::make_shared<core::LocalDataset>(
      core::auv_features(prm, lqr, core::generate_auv_dataset(prm, lqr, 2019, 1), core::ImportanceMode::kOnPolicy));
  core::ProblemSpec spec;
  spec.theta_prior = Eigen::VectorXd::Zero(3);
  const core::Graph g = core::graph_from_edges(1, {});
  for (auto kind : {core::AlgorithmKind::kFastDiffusion, core::AlgorithmKind::kGtd2, core::AlgorithmKind::kAlg2}) {
    core::AlgorithmParams fixed;
    fixed.kind = kind;
    fixed.minibatch = 2;
    fixed.q = 0.01;
    fixed.steps = {1.5e-7, 2e-7, kind == core::AlgorithmKind::kFastDiffusion ? 0.0 : 0.06};
    core::AlgorithmParams by_j = fixed;
    by_j.iterations = 30;
    by_j.minibatch = 7;  // not read when iterations is given
    auto a = core::make_agent_algorithm(0, data, spec, fixed, g, Eigen::MatrixXd::Identity(1, 1), 2019);
    auto b = core::make_agent_algorithm(0, data, spec, by_j, g, Eigen::MatrixXd::Identity(1, 1), 2019);
    ASSERT_EQ(b->iterations_per_epoch(), 30);
    for (int r = 0; r < 30 * 50; ++r) {
      a->local_step();
      a->combine({});
      b->local_step();
      b->combine({});
    }
    for (int i = 0; i < 6; ++i) ASSERT_TRUE(same_bits(a->psi()[static_cast<std::size_t>(i)], b->psi()[static_cast<std::size_t>(i)])) << i;
    EXPECT_NE(a->psi()[0], 0.0);
  }
}

TEST(RaggedMinibatches, AnAgentAloneWithUnequalMinibatchesConvergesToItsOwnSaddlePoint) {
  // N = 61 samples in J = 10 minibatches (7 or 6 samples each): sample-weighted, the epoch's
  // gradient is the agent's mean, so Fast Diffusion alone converges to its own eq. 36.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> nd;
  auto data = std::make_shared<core::LocalDataset>();
  data->M = 3;
  data->gamma = 0.5;
  for (int n = 0; n < 61; ++n) {
    for (int i = 0; i < 3; ++i) data->x.push_back(nd(rng)), data->x_next.push_back(nd(rng));
    data->r.push_back(nd(rng));
    data->xi.push_back(0.5 + 0.5 * std::abs(nd(rng)));
  }
  data->finalize();
  core::ProblemSpec spec;
  spec.theta_prior = Eigen::VectorXd::Zero(3);
  core::AlgorithmParams p;
  p.kind = core::AlgorithmKind::kFastDiffusion;
  p.iterations = 10;
  p.q = 1.0;
  // The auto rule's steps for these ragged minibatches (its edges weigh them as the algorithm does).
  const core::BlockSteps mu = core::auto_steps(core::local_step_edges(*data, spec, 10), 1.0);
  p.steps.mu_theta = mu.theta;
  p.steps.mu_omega = mu.omega;
  const core::Graph g = core::graph_from_edges(1, {});
  auto alg = core::make_agent_algorithm(0, data, spec, p, g, Eigen::MatrixXd::Identity(1, 1), 2019);
  ASSERT_EQ(alg->iterations_per_epoch(), 10);
  const core::SaddlePoint sp =
      core::solve_saddle_point(core::local_estimates(*data, core::Regulariser::kIdentity), spec.eta, spec.theta_prior);
  int epochs = 0;
  for (; epochs < 50000 && (alg->theta() - sp.theta).norm() > 1e-9 * sp.theta.norm(); ++epochs)
    for (int i = 0; i < 10; ++i) {
      alg->local_step();
      alg->combine({});
    }
  EXPECT_LT((alg->theta() - sp.theta).norm(), 1e-9 * sp.theta.norm())
      << epochs << " epochs: " << alg->theta().transpose() << " vs " << sp.theta.transpose();
  core::AlgorithmParams q = p;
  q.iterations = 62;
  EXPECT_THROW(core::make_agent_algorithm(0, data, spec, q, g, Eigen::MatrixXd::Identity(1, 1), 2019), core::InvalidArgument);
}

// ---- the round trip: fdpe-sim's own export, read back as kind: dataset ----------------------

namespace {

/// cfg's text with its scenario section replaced by a dataset over dir/dataset/features.csv
/// (columns features and its xi), and minibatch B by iterations J.
std::string as_dataset(std::string text, const fs::path& features_csv, int M, double gamma, int J) {
  const auto s = text.find("\nscenario:"), a = text.find("\nalgorithm:");
  const std::string scen = "\nscenario:\n  kind: dataset\n  features: {kind: columns}\n  dataset:\n    path: " +
                           features_csv.string() + "\n    agent_column: agent\n    x: \"x_{0.." + std::to_string(M - 1) +
                           "}\"\n    x_next: \"x_next_{0.." + std::to_string(M - 1) +
                           "}\"\n    reward: r\n    weights: xi\n    gamma: " + g17(gamma) + "\n";
  text = text.substr(0, s) + scen + text.substr(a);
  const auto mb = text.find("  minibatch:");
  const auto eol = text.find('\n', mb);
  return text.substr(0, mb) + "  iterations: " + std::to_string(J) + text.substr(eol);
}

void expect_round_trip(const std::string& preset, int epochs) {
  TempDir dir("fdpe-roundtrip");
  config::Config gen = config::load_config(std::string(FDPE_CONFIG_DIR) + "/" + preset);
  gen.algorithm.epochs = epochs;
  const problem::Scenario sg = problem::build_scenario(gen);
  report::export_dataset(dir.path(), gen, sg);
  std::string text = read_text(std::string(FDPE_CONFIG_DIR) + "/" + preset);
  write_text(dir / "back.yaml", as_dataset(text, dir / "dataset" / "features.csv", sg.agents.front().data->M,
                                           gen.scenario.gamma(), sg.J()));
  config::Config back = config::load_config((dir / "back.yaml").string());
  back.algorithm.epochs = epochs;
  const problem::Scenario sb = problem::build_scenario(back);
  ASSERT_EQ(sb.K(), sg.K());
  EXPECT_EQ(sb.theta_o.size(), 0);  // no reference but theta_emp
  for (std::size_t r = 0; r < gen.algorithm.runs.size(); ++r) {
    const auto a = sim::run_simulation(sg, gen, gen.algorithm.runs[r], static_cast<std::uint32_t>(r));
    const auto b = sim::run_simulation(sb, back, back.algorithm.runs[r], static_cast<std::uint32_t>(r));
    ASSERT_EQ(a.final_theta.size(), b.final_theta.size());
    for (std::size_t k = 0; k < a.final_theta.size(); ++k)
      for (Eigen::Index i = 0; i < a.final_theta[k].size(); ++i)
        ASSERT_TRUE(same_bits(a.final_theta[k](i), b.final_theta[k](i))) << preset << " run " << r << " agent " << k;
  }
  for (Eigen::Index i = 0; i < sg.empirical.theta.size(); ++i)
    EXPECT_TRUE(same_bits(sg.empirical.theta(i), sb.empirical.theta(i)));
}

}  // namespace

TEST(RoundTrip, TheAuvDefaultExportReadBackAsColumnsGivesTheSameBits) { expect_round_trip("auv-default.yaml", 2000); }

TEST(RoundTrip, TheMdpRegionsExportReadBackAsColumnsGivesTheSameBits) { expect_round_trip("mdp-regions.yaml", 100); }
