// fdpe_report: results files parse back bit for bit, the summary carries its fields, the dataset
// export has the documented shapes, and an independent exact recomputation of theta_emp
// (scripts/check_theta_emp.py) agrees with the project's.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "fdpe/report/report.hpp"
#include "fdpe/sim/simulator.hpp"

namespace fs = std::filesystem;
using fdpe::report::double_hex;
using nlohmann::json;

namespace {

std::uint64_t bits(double v) {
  std::uint64_t b = 0;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

double parse(const std::string& s) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  EXPECT_EQ(*end, '\0') << "not a number: '" << s << "'";
  return v;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  EXPECT_TRUE(in.good()) << "cannot read " << p;
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

using Table = std::vector<std::vector<std::string>>;

// Plain comma split (our files quote nothing in these tests), one row per line.
Table read_csv(const fs::path& p) {
  Table t;
  std::istringstream in(slurp(p));
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> row;
    std::string field;
    std::istringstream ls(line);
    while (std::getline(ls, field, ',')) row.push_back(field);
    if (!line.empty() && line.back() == ',') row.emplace_back();
    t.push_back(std::move(row));
  }
  return t;
}

json read_json(const fs::path& p) { return json::parse(slurp(p)); }

// A fresh directory per test, removed afterwards unless FDPE_KEEP_TEST_OUTPUT is set.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::temp_directory_path() /
            ("fdpe_report_" + std::to_string(::getpid()) + "_" + info->test_suite_name() + "_" + info->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    if (std::getenv("FDPE_KEEP_TEST_OUTPUT") == nullptr) {
      std::error_code ec;
      fs::remove_all(path_, ec);
    }
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

fdpe::config::RunConfig run_config(const std::string& name, fdpe::core::AlgorithmKind kind, double mu_t, double mu_w,
                                   double decay) {
  fdpe::config::RunConfig r;
  r.name = name;
  r.kind = kind;
  r.steps.mu_theta = mu_t;
  r.steps.mu_omega = mu_w;
  r.steps.decay = decay;
  return r;
}

// The small scenario of the brief: 5 agents, 20 samples each, B = 2.
fdpe::config::Config small_config(bool ring) {
  fdpe::config::Config cfg;
  cfg.source = "test_report";
  cfg.swarm.agents = 5;
  cfg.swarm.seed = 11;
  cfg.swarm.run_id = "report-test";
  cfg.scenario.auv.samples = 20;
  cfg.algorithm.minibatch = 2;
  cfg.algorithm.epochs = 5;
  if (ring) {
    cfg.topology.kind = "explicit";
    cfg.topology.edges = {{0, 1}, {1, 2}, {2, 3}, {3, 4}, {0, 4}};
  } else {
    cfg.topology.kind = "random_geometric";
    cfg.topology.radius = 0.6;
  }
  using fdpe::core::AlgorithmKind;
  cfg.algorithm.runs = {run_config("fast_diffusion", AlgorithmKind::kFastDiffusion, 1.5e-7, 2e-7, 0.0),
                        run_config("gtd2", AlgorithmKind::kGtd2, 3.75e-7, 5e-7, 0.06),
                        run_config("alg2", AlgorithmKind::kAlg2, 5e-7, 5e-7, 0.06)};
  cfg.output.dir = "unused";
  return cfg;
}

// Hand-made runs with awkward doubles, one of them diverged.
std::vector<fdpe::problem::RunResult> fake_runs(int K, int M) {
  using fdpe::core::AlgorithmKind;
  std::vector<fdpe::problem::RunResult> runs(3);
  const AlgorithmKind kinds[] = {AlgorithmKind::kFastDiffusion, AlgorithmKind::kGtd2, AlgorithmKind::kAlg2};
  const char* names[] = {"fast_diffusion", "gtd2", "alg2"};
  for (int r = 0; r < 3; ++r) {
    auto& run = runs[static_cast<std::size_t>(r)];
    run.name = names[r];
    run.kind = kinds[r];
    run.seconds = 0.25 * (r + 1);
    for (int e = 0; e <= 40; ++e) {
      fdpe::problem::EpochMetrics m;
      m.epoch = e;
      m.sq_error = 10.0 * std::exp(-0.1 * (r + 1) * e) + 1.0 / 3.0 * r;
      m.sq_emp_error = 7.0 * std::exp(-0.4 * e / (r + 1)) + 1e-300 * r;
      m.disagreement = 0.1 / (1 + e);
      run.curve.push_back(m);
      if (r == 2 && e == 25) break;
    }
    for (int k = 0; k < K; ++k) {
      Eigen::VectorXd t(M);
      for (int i = 0; i < M; ++i) t(i) = std::sqrt(2.0 + k) * (i + 1) / 3.0 - 0.1 * r;
      run.final_theta.push_back(t);
    }
  }
  runs[2].diverged = true;
  runs[2].diverged_epoch = 26;
  runs[2].error = "agent 3 diverged at epoch 26 (norm 1e9)";
  runs[2].curve.back().sq_error = std::numeric_limits<double>::infinity();
  runs[2].final_theta[1](0) = std::numeric_limits<double>::quiet_NaN();
  return runs;
}

int run_check_script(const fs::path& dir, const std::string& extra = "") {
  const std::string cmd = std::string("'") + FDPE_TEST_PYTHON3 + "' '" + FDPE_CHECK_THETA_EMP_SCRIPT + "' " + extra +
                          " '" + dir.string() + "'";
  const int rc = std::system(cmd.c_str());
  if (rc == -1 || !WIFEXITED(rc)) return -1;
  return WEXITSTATUS(rc);
}

}  // namespace

TEST(ReportHex, BitPatternsRoundTrip) {
  EXPECT_EQ(double_hex(1.0), "3ff0000000000000");
  EXPECT_EQ(double_hex(-0.0), "8000000000000000");
  EXPECT_EQ(double_hex(5e-324), "0000000000000001");
  for (double v : {0.1, 1.0 / 3.0, -7.0953012345678901, 1e308, 2.2250738585072014e-308})
    EXPECT_EQ(bits(fdpe::report::double_from_hex(double_hex(v))), bits(v));
  EXPECT_THROW(fdpe::report::double_from_hex("123"), std::invalid_argument);
  EXPECT_THROW(fdpe::report::double_from_hex("zz00000000000000"), std::invalid_argument);
}

TEST(ReportCsv, CurveRoundTripsBitForBit) {
  TempDir tmp;
  fdpe::problem::RunResult r;
  r.name = "fd";
  const double vals[] = {0.1, 1.0 / 3.0, 5e-324, 1e-300, 123456789.123456789, -0.0, 2.0 / 3.0e10,
                         std::nextafter(1.0, 2.0)};
  std::int64_t e = 0;
  for (double v : vals) {
    fdpe::problem::EpochMetrics m;
    m.epoch = e++;
    m.sq_error = v;
    m.sq_emp_error = v * 7.0;
    m.disagreement = std::sqrt(std::abs(v));
    r.curve.push_back(m);
  }
  fdpe::problem::EpochMetrics nan_row;
  nan_row.epoch = e;
  nan_row.sq_error = std::numeric_limits<double>::quiet_NaN();
  nan_row.sq_emp_error = std::numeric_limits<double>::infinity();
  r.curve.push_back(nan_row);

  const fs::path p = tmp.path() / "curve.csv";
  fdpe::report::write_curve_csv(p, r);
  const Table t = read_csv(p);
  ASSERT_EQ(t.size(), r.curve.size() + 1);
  EXPECT_EQ(t[0], (std::vector<std::string>{"epoch", "sq_error", "sq_emp_error", "disagreement"}));
  for (std::size_t i = 0; i < r.curve.size(); ++i) {
    const auto& row = t[i + 1];
    ASSERT_EQ(row.size(), 4u);
    const auto& m = r.curve[i];
    EXPECT_EQ(std::stoll(row[0]), m.epoch);
    if (std::isnan(m.sq_error)) {
      EXPECT_TRUE(std::isnan(parse(row[1])));
      EXPECT_TRUE(std::isinf(parse(row[2])));
    } else {
      EXPECT_EQ(bits(parse(row[1])), bits(m.sq_error)) << row[1];
      EXPECT_EQ(bits(parse(row[2])), bits(m.sq_emp_error)) << row[2];
    }
    EXPECT_EQ(bits(parse(row[3])), bits(m.disagreement)) << row[3];
  }
}

TEST(ReportCsv, FinalThetasRoundTripAsTextAndHex) {
  TempDir tmp;
  const int K = 4, M = 3;
  const auto runs = fake_runs(K, M);
  const fs::path p = tmp.path() / "final_theta.csv";
  fdpe::report::write_final_thetas_csv(p, runs);
  const Table t = read_csv(p);
  ASSERT_EQ(t.size(), 1u + 3u * K);
  EXPECT_EQ(t[0], (std::vector<std::string>{"algorithm", "agent", "theta_0", "theta_1", "theta_2", "hex_0", "hex_1",
                                            "hex_2"}));
  std::size_t row = 1;
  for (const auto& r : runs) {
    for (int k = 0; k < K; ++k, ++row) {
      const auto& f = t[row];
      ASSERT_EQ(f.size(), static_cast<std::size_t>(2 + 2 * M));
      EXPECT_EQ(f[0], r.name);
      EXPECT_EQ(std::stoi(f[1]), k);
      for (int i = 0; i < M; ++i) {
        const double want = r.final_theta[static_cast<std::size_t>(k)](i);
        const double from_hex = fdpe::report::double_from_hex(f[static_cast<std::size_t>(2 + M + i)]);
        EXPECT_EQ(bits(from_hex), bits(want));
        if (std::isnan(want))
          EXPECT_TRUE(std::isnan(parse(f[static_cast<std::size_t>(2 + i)])));
        else
          EXPECT_EQ(bits(parse(f[static_cast<std::size_t>(2 + i)])), bits(want)) << f[static_cast<std::size_t>(2 + i)];
      }
    }
  }
}

TEST(ReportCsv, FinalThetasRejectMixedDimensions) {
  TempDir tmp;
  auto runs = fake_runs(2, 3);
  runs[1].final_theta[0] = Eigen::VectorXd::Zero(2);
  EXPECT_THROW(fdpe::report::write_final_thetas_csv(tmp.path() / "x.csv", runs), std::invalid_argument);
}

TEST(ReportIo, FailuresThrowNamingThePath) {
  TempDir tmp;
  const auto runs = fake_runs(2, 3);
  const fs::path bad = tmp.path() / "no" / "such" / "dir" / "curve.csv";
  try {
    fdpe::report::write_curve_csv(bad, runs[0]);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(bad.string()), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
  }
  // A results folder that is a regular file cannot be created.
  const fs::path file = tmp.path() / "plain-file";
  std::ofstream(file) << "x";
  const auto cfg = small_config(true);
  fdpe::report::ReportContext ctx;
  ctx.cfg = &cfg;
  try {
    fdpe::report::write_results(file / "results", ctx, runs);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find((file / "results").string()), std::string::npos) << e.what();
  }
}

TEST(ReportSummary, CarriesConfigReferencesAndRuns) {
  const auto cfg = small_config(true);
  const auto runs = fake_runs(5, 3);
  fdpe::report::ReportContext ctx;
  ctx.cfg = &cfg;
  ctx.theta_o = Eigen::Vector3d(-7.0, -1.25, -4.5);
  ctx.theta_emp = Eigen::Vector3d(-7.5, -1.0, -4.0);
  ctx.omega_emp = Eigen::Vector3d(0.5, 0.25, 0.125);
  ctx.extra = {{"launcher", "unit-test"}};
  const json j = fdpe::report::summary_json(ctx, runs, {"curves/a.csv", "curves/b.csv", "curves/c.csv"});

  EXPECT_EQ(j["run_id"], "report-test");
  EXPECT_EQ(j["K"], 5);
  EXPECT_EQ(j["N"], 20);
  EXPECT_EQ(j["B"], 2);
  EXPECT_EQ(j["J"], 10);
  EXPECT_EQ(j["epochs"], 5);
  EXPECT_EQ(j["seed"], 11);
  EXPECT_EQ(j["U"], "identity");
  EXPECT_DOUBLE_EQ(j["q"].get<double>(), 0.2);
  EXPECT_EQ(j["theta_o"].size(), 3u);
  EXPECT_EQ(j["theta_emp"][0].get<double>(), -7.5);
  EXPECT_EQ(j["theta_emp_hex"][0], double_hex(-7.5));
  EXPECT_DOUBLE_EQ(j["emp_gap_sq"].get<double>(), 0.25 + 0.0625 + 0.25);
  EXPECT_TRUE(j["lqr"].is_null());
  EXPECT_EQ(j["importance"]["agents"], 0);
  EXPECT_EQ(j["extra"]["launcher"], "unit-test");

  ASSERT_EQ(j["runs"].size(), 3u);
  const json& fd = j["runs"][0];
  EXPECT_EQ(fd["name"], "fast_diffusion");
  EXPECT_EQ(fd["kind"], fdpe::core::to_string(fdpe::core::AlgorithmKind::kFastDiffusion));
  EXPECT_EQ(fd["epochs_completed"], 40);
  EXPECT_EQ(fd["final"]["epoch"], 40);
  EXPECT_EQ(fd["final"]["sq_error"].get<double>(), runs[0].curve.back().sq_error);
  EXPECT_EQ(fd["final"]["sq_emp_error"].get<double>(), runs[0].curve.back().sq_emp_error);
  EXPECT_EQ(fd["final"]["disagreement"].get<double>(), runs[0].curve.back().disagreement);
  EXPECT_FALSE(fd["diverged"].get<bool>());
  EXPECT_TRUE(fd["diverged_epoch"].is_null());
  EXPECT_DOUBLE_EQ(fd["seconds"].get<double>(), 0.25);
  EXPECT_EQ(fd["curve_file"], "curves/a.csv");
  EXPECT_DOUBLE_EQ(fd["steps"]["mu_theta"].get<double>(), 1.5e-7);
  EXPECT_EQ(fd["agents"], 5);

  const json& a2 = j["runs"][2];
  EXPECT_TRUE(a2["diverged"].get<bool>());
  EXPECT_EQ(a2["diverged_epoch"], 26);
  EXPECT_EQ(a2["error"], runs[2].error);
  EXPECT_EQ(a2["epochs_completed"], 25);
  EXPECT_TRUE(a2["final"]["sq_error"].is_null());  // infinity has no JSON form
  EXPECT_TRUE(a2["final_theta_mean"][0].is_null());
}

TEST(ReportSummary, FromScenarioHasLqrAndImportance) {
  const auto cfg = small_config(true);
  const auto sc = fdpe::problem::build_scenario(cfg);
  const auto ctx = fdpe::report::make_report_context(cfg, sc);
  TempDir tmp;
  fdpe::report::write_summary_json(tmp.path() / "summary.json", ctx, {});
  const json j = read_json(tmp.path() / "summary.json");
  EXPECT_NEAR(j["lqr"]["p_star"].get<double>(), 8.30393, 1e-4);
  EXPECT_NEAR(j["lqr"]["d_star"].get<double>(), -5.84946, 1e-4);
  EXPECT_NEAR(j["lqr"]["closed_loop_eigenvalue"]["re"].get<double>(), 0.8457, 1e-4);
  EXPECT_NEAR(std::abs(j["lqr"]["closed_loop_eigenvalue"]["im"].get<double>()), 0.1354, 1e-4);
  EXPECT_LT(j["lqr"]["dare_residual"].get<double>(), 1e-8);
  EXPECT_LT(j["lqr"]["lyapunov_residual"].get<double>(), 1e-8);
  EXPECT_EQ(j["importance"]["agents"], 5);
  EXPECT_EQ(j["importance"]["mode"], "on_policy");
  EXPECT_TRUE(j["importance"]["collapsed_agents"].empty());
  EXPECT_EQ(j["topology"]["edges"], 5);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(j["theta_emp_hex"][static_cast<std::size_t>(i)], double_hex(sc.empirical.theta(i)));
    EXPECT_EQ(bits(j["theta_o"][static_cast<std::size_t>(i)].get<double>()), bits(sc.theta_o(i)));
  }
  EXPECT_EQ(bits(j["emp_gap_sq"].get<double>()), bits((sc.empirical.theta - sc.theta_o).squaredNorm()));
}

TEST(ReportDataset, ExportHasDocumentedShapesAndExactValues) {
  TempDir tmp;
  const auto cfg = small_config(true);
  const auto sc = fdpe::problem::build_scenario(cfg);
  const auto files = fdpe::report::export_dataset(tmp.path(), cfg, sc);
  const fs::path ds = tmp.path() / "dataset";
  for (const char* f : {"transitions.csv", "features.csv", "behaviour.csv", "topology.csv", "combination_matrix.csv",
                        "meta.json"}) {
    EXPECT_TRUE(fs::exists(ds / f)) << f;
    EXPECT_NE(std::find(files.begin(), files.end(), ds / f), files.end()) << f;
  }
  EXPECT_FALSE(fs::exists(ds / "positions.csv"));  // explicit graph: no positions
  const int K = 5, N = 20, M = 3;

  const Table tr = read_csv(ds / "transitions.csv");
  ASSERT_EQ(tr.size(), static_cast<std::size_t>(1 + K * N));
  EXPECT_EQ(tr[0], (std::vector<std::string>{"agent", "n", "y", "z", "a", "r", "y_next", "z_next"}));
  for (std::size_t i = 1; i < tr.size(); ++i) ASSERT_EQ(tr[i].size(), 8u) << "row " << i;
  const auto& raw3 = sc.raw[3];
  const auto& row = tr[static_cast<std::size_t>(1 + 3 * N + 7)];
  EXPECT_EQ(row[0], "3");
  EXPECT_EQ(row[1], "7");
  EXPECT_EQ(bits(parse(row[2])), bits(raw3.states[14]));
  EXPECT_EQ(bits(parse(row[3])), bits(raw3.states[15]));
  EXPECT_EQ(bits(parse(row[4])), bits(raw3.actions[7]));
  EXPECT_EQ(bits(parse(row[5])), bits(raw3.rewards[7]));
  EXPECT_EQ(bits(parse(row[6])), bits(raw3.next_states[14]));
  EXPECT_EQ(bits(parse(row[7])), bits(raw3.next_states[15]));

  const Table ft = read_csv(ds / "features.csv");
  ASSERT_EQ(ft.size(), static_cast<std::size_t>(1 + K * N));
  EXPECT_EQ(ft[0], (std::vector<std::string>{"agent", "n", "x_0", "x_1", "x_2", "x_next_0", "x_next_1", "x_next_2",
                                             "r", "xi"}));
  for (int k = 0; k < K; ++k)
    for (int n = 0; n < N; ++n) {
      const auto& f = ft[static_cast<std::size_t>(1 + k * N + n)];
      ASSERT_EQ(f.size(), static_cast<std::size_t>(4 + 2 * M));
      const auto& d = *sc.agents[static_cast<std::size_t>(k)].data;
      const auto o = static_cast<std::size_t>(n * M);
      for (int i = 0; i < M; ++i) {
        EXPECT_EQ(bits(parse(f[static_cast<std::size_t>(2 + i)])), bits(d.x[o + static_cast<std::size_t>(i)]));
        EXPECT_EQ(bits(parse(f[static_cast<std::size_t>(2 + M + i)])), bits(d.x_next[o + static_cast<std::size_t>(i)]));
      }
      EXPECT_EQ(bits(parse(f[static_cast<std::size_t>(2 + 2 * M)])), bits(d.r[static_cast<std::size_t>(n)]));
      EXPECT_EQ(bits(parse(f[static_cast<std::size_t>(3 + 2 * M)])), bits(d.xi[static_cast<std::size_t>(n)]));
    }

  const Table bh = read_csv(ds / "behaviour.csv");
  ASSERT_EQ(bh.size(), static_cast<std::size_t>(1 + K));
  EXPECT_EQ(bh[0], (std::vector<std::string>{"agent", "p_k", "d_k"}));
  EXPECT_EQ(bits(parse(bh[2][1])), bits(sc.raw[1].behaviour[0]));
  EXPECT_EQ(bits(parse(bh[2][2])), bits(sc.raw[1].behaviour[1]));

  const Table tp = read_csv(ds / "topology.csv");
  ASSERT_EQ(tp.size(), 1u + 5u);
  EXPECT_EQ(tp[0], (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(tp[1], (std::vector<std::string>{"0", "1"}));
  EXPECT_EQ(tp[2], (std::vector<std::string>{"0", "4"}));

  const Table L = read_csv(ds / "combination_matrix.csv");
  ASSERT_EQ(L.size(), static_cast<std::size_t>(K));
  for (int i = 0; i < K; ++i) {
    ASSERT_EQ(L[static_cast<std::size_t>(i)].size(), static_cast<std::size_t>(K));
    for (int j = 0; j < K; ++j)
      EXPECT_EQ(bits(parse(L[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)])), bits(sc.net.L(i, j)));
  }

  const json meta = read_json(ds / "meta.json");
  EXPECT_EQ(meta["K"], K);
  EXPECT_EQ(meta["N"], N);
  EXPECT_EQ(meta["M"], M);
  EXPECT_EQ(meta["B"], 2);
  EXPECT_EQ(meta["J"], 10);
  EXPECT_EQ(meta["U"], "identity");
  EXPECT_EQ(bits(meta["gamma"].get<double>()), bits(0.99));
  EXPECT_EQ(bits(meta["eta"].get<double>()), bits(cfg.algorithm.eta));
  EXPECT_EQ(bits(meta["q"].get<double>()), bits(cfg.q()));
  ASSERT_EQ(meta["tau"].size(), static_cast<std::size_t>(K));
  EXPECT_EQ(bits(meta["tau"][0].get<double>()), bits(sc.tau[0]));
  ASSERT_EQ(meta["theta_prior"].size(), static_cast<std::size_t>(M));
  for (int i = 0; i < M; ++i) {
    const auto si = static_cast<std::size_t>(i);
    EXPECT_EQ(bits(meta["theta_emp"][si].get<double>()), bits(sc.empirical.theta(i)));
    EXPECT_EQ(bits(parse(meta["theta_emp_text"][si].get<std::string>())), bits(sc.empirical.theta(i)));
    EXPECT_EQ(meta["theta_emp_hex"][si], double_hex(sc.empirical.theta(i)));
    EXPECT_EQ(meta["omega_emp_hex"][si], double_hex(sc.empirical.omega(i)));
    EXPECT_EQ(meta["theta_o_hex"][si], double_hex(sc.theta_o(i)));
  }
}

TEST(ReportDataset, GeneratedGraphExportsPositions) {
  TempDir tmp;
  const auto cfg = small_config(false);
  const auto sc = fdpe::problem::build_scenario(cfg);
  fdpe::report::export_dataset(tmp.path(), cfg, sc);
  const Table pos = read_csv(tmp.path() / "dataset" / "positions.csv");
  ASSERT_EQ(pos.size(), 6u);
  EXPECT_EQ(pos[0], (std::vector<std::string>{"agent", "x", "y"}));
  EXPECT_EQ(bits(parse(pos[4][1])), bits(sc.net.graph.positions[3].first));
  const Table tp = read_csv(tmp.path() / "dataset" / "topology.csv");
  EXPECT_EQ(tp.size(), 1 + sc.net.graph.edges().size());
}

// The independent check: exact rational recomputation of eq. 36 from the exported features.
TEST(ReportCheckScript, AgreesOnRingTopology) {
  TempDir tmp;
  const auto cfg = small_config(true);
  const auto sc = fdpe::problem::build_scenario(cfg);
  fdpe::report::export_dataset(tmp.path(), cfg, sc);
  EXPECT_EQ(run_check_script(tmp.path()), 0);
}

TEST(ReportCheckScript, AgreesOnRandomGeometricWithUEqualsC) {
  TempDir tmp;
  auto cfg = small_config(false);
  cfg.algorithm.U = fdpe::core::Regulariser::kC;
  cfg.algorithm.theta_prior = {-1.0, 0.5, 0.25};
  const auto sc = fdpe::problem::build_scenario(cfg);
  fdpe::report::export_dataset(tmp.path(), cfg, sc);
  EXPECT_EQ(run_check_script(tmp.path() / "dataset", "--quiet"), 0);
}

TEST(ReportCheckScript, AgreesOnAFiniteMdpWithRandomFeaturesAndUEqualsC) {
  TempDir tmp;
  auto cfg = fdpe::config::load_config(std::string(FDPE_CONFIG_DIR) + "/mdp-regions.yaml");
  cfg.swarm.agents = 8;
  cfg.topology.radius = 0.6;
  cfg.scenario.auv.samples = 200;
  cfg.scenario.mdp.states = 40;
  cfg.scenario.mdp.features = 7;
  cfg.scenario.mdp.feature_kind = fdpe::core::MdpFeatures::kRandom;
  cfg.scenario.mdp.regions = 4;
  cfg.algorithm.U = fdpe::core::Regulariser::kC;
  cfg.algorithm.q = 0.05;
  const auto sc = fdpe::problem::build_scenario(cfg);
  fdpe::report::export_dataset(tmp.path(), cfg, sc);
  const json meta = read_json(tmp.path() / "dataset" / "meta.json");
  EXPECT_EQ(meta["scenario"], "finite_mdp");
  EXPECT_EQ(meta["importance"], "exact");
  ASSERT_TRUE(meta.contains("finite_mdp"));
  EXPECT_EQ(meta["finite_mdp"]["X"].size(), 40u);
  EXPECT_EQ(run_check_script(tmp.path(), "--quiet"), 0);
}

TEST(ReportCheckScript, DetectsATamperedThetaEmp) {
  TempDir tmp;
  const auto cfg = small_config(true);
  const auto sc = fdpe::problem::build_scenario(cfg);
  fdpe::report::export_dataset(tmp.path(), cfg, sc);
  const fs::path mp = tmp.path() / "dataset" / "meta.json";
  json meta = read_json(mp);
  const double t0 = sc.empirical.theta(0) * (1.0 + 1e-6);
  meta["theta_emp"][0] = t0;
  meta["theta_emp_text"][0] = fdpe::report::format_double(t0);
  std::ofstream(mp) << meta.dump(2);
  EXPECT_EQ(run_check_script(tmp.path(), "--quiet"), 1);
  EXPECT_EQ(run_check_script(tmp.path(), "--quiet --tol 1e-3"), 0);
}

TEST(ReportFigure, MissingGnuplotIsReportedNotThrown) {
  TempDir tmp;
  const auto cfg = small_config(true);
  fdpe::report::ReportContext ctx;
  ctx.cfg = &cfg;
  fdpe::report::PlotOptions opts;
  opts.gnuplot = "/nonexistent/bin/gnuplot";
  std::string msg;
  bool ok = true;
  EXPECT_NO_THROW(ok = fdpe::report::plot_figure1(tmp.path(), ctx, fake_runs(5, 3), &msg, opts));
  EXPECT_FALSE(ok);
  EXPECT_NE(msg.find("gnuplot"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(tmp.path() / "figure1.png"));
  // An unwritable folder is reported too.
  const fs::path file = tmp.path() / "plain-file";
  std::ofstream(file) << "x";
  EXPECT_NO_THROW(ok = fdpe::report::plot_figure1(file / "sub", ctx, fake_runs(5, 3), &msg));
  EXPECT_FALSE(ok);
  EXPECT_FALSE(msg.empty());
}

TEST(ReportFigure, PlotsDivergedAndDegenerateRuns) {
  TempDir tmp;
  const auto cfg = small_config(true);
  fdpe::report::ReportContext ctx;
  ctx.cfg = &cfg;
  ctx.theta_o = Eigen::Vector3d(-7.0, -1.25, -4.5);
  ctx.theta_emp = Eigen::Vector3d(-7.5, -1.0, -4.0);
  ctx.graph = fdpe::core::graph_from_edges(5, {{0, 1}, {1, 2}, {2, 3}, {3, 4}, {0, 4}});  // no positions
  auto runs = fake_runs(5, 3);
  runs[1].curve[3].sq_emp_error = 0.0;  // dropped on the log axis
  runs[1].curve[4].sq_emp_error = std::numeric_limits<double>::quiet_NaN();
  fdpe::problem::RunResult empty;  // nothing plottable at all
  empty.name = "empty run";
  empty.kind = fdpe::core::AlgorithmKind::kGtd2;
  runs.push_back(empty);
  std::string msg;
  const bool ok = fdpe::report::plot_figure1(tmp.path(), ctx, runs, &msg);
  if (!ok && msg.find("not found") != std::string::npos) GTEST_SKIP() << msg;
  ASSERT_TRUE(ok) << msg;
  EXPECT_GT(fs::file_size(tmp.path() / "figure1.png"), 1000u);
  EXPECT_TRUE(fs::exists(tmp.path() / "figure1.gp"));
  // Nothing at all to draw still gives a figure.
  fdpe::report::ReportContext bare;
  bare.cfg = &cfg;
  const fs::path d2 = tmp.path() / "bare";
  ASSERT_TRUE(fdpe::report::plot_figure1(d2, bare, {}, &msg)) << msg;
  EXPECT_TRUE(fs::exists(d2 / "figure1.png"));
}

// Logged data has no theta_o (every sq_error is NaN): alone.png draws the distance to theta_emp.
TEST(ReportFigure, AloneWithoutThetaOIsDrawnAgainstThetaEmp) {
  TempDir tmp;
  auto runs = fake_runs(5, 3);
  for (auto& r : runs)
    for (auto& m : r.curve) m.sq_error = std::numeric_limits<double>::quiet_NaN();
  fdpe::report::AloneComparison c;
  c.network = &runs[0];
  c.alone = {runs[0], runs[0]};
  std::string msg;
  EXPECT_FALSE(fdpe::report::plot_alone(tmp.path() / "o", c, "t", &msg));
  if (msg.find("not found") != std::string::npos) GTEST_SKIP() << msg;
  EXPECT_EQ(msg, "alone.png: no curve has a positive finite error to draw");
  c.against_theta_o = false;
  ASSERT_TRUE(fdpe::report::plot_alone(tmp.path() / "emp", c, "t", &msg)) << msg;
  EXPECT_GT(fs::file_size(tmp.path() / "emp" / "alone.png"), 1000u);
  std::ifstream gp(tmp.path() / "emp" / "alone.gp");
  const std::string script((std::istreambuf_iterator<char>(gp)), std::istreambuf_iterator<char>());
  EXPECT_NE(script.find("θ_{emp}"), std::string::npos) << script;
}

TEST(ReportResults, WritesTheWholeFolder) {
  TempDir tmp;
  auto cfg = small_config(false);
  cfg.algorithm.epochs = 4;
  const auto sc = fdpe::problem::build_scenario(cfg);
  std::vector<fdpe::problem::RunResult> runs;
  for (std::uint32_t i = 0; i < cfg.algorithm.runs.size(); ++i)
    runs.push_back(fdpe::sim::run_simulation(sc, cfg, cfg.algorithm.runs[i], i));
  runs[2].name = "alg2 / variant";  // not a file name as it stands
  const auto ctx = fdpe::report::make_report_context(cfg, sc);
  const fs::path dir = tmp.path() / "results";
  std::string plot_error = "stale";
  const auto files = fdpe::report::write_results(dir, ctx, runs, &plot_error);
  const bool have_plot = plot_error.empty();
  if (!have_plot) {
    EXPECT_NE(plot_error.find("not found"), std::string::npos) << plot_error;
  }

  auto listed = [&](const fs::path& p) { return std::find(files.begin(), files.end(), p) != files.end(); };
  for (const fs::path rel : {"curves/fast_diffusion.csv", "curves/gtd2.csv", "curves/alg2___variant.csv",
                             "final_theta.csv", "summary.json", "dataset/features.csv", "dataset/meta.json",
                             "dataset/positions.csv"}) {
    EXPECT_TRUE(fs::exists(dir / rel)) << rel;
    EXPECT_TRUE(listed(dir / rel)) << rel;
  }
  EXPECT_EQ(listed(dir / "figure1.png"), have_plot);

  const json j = read_json(dir / "summary.json");
  ASSERT_EQ(j["runs"].size(), 3u);
  EXPECT_EQ(j["runs"][2]["curve_file"], "curves/alg2___variant.csv");
  EXPECT_EQ(j["runs"][0]["epochs_completed"], runs[0].curve.empty() ? 0 : runs[0].curve.back().epoch);

  const Table c = read_csv(dir / "curves/fast_diffusion.csv");
  ASSERT_EQ(c.size(), runs[0].curve.size() + 1);
  for (std::size_t i = 0; i < runs[0].curve.size(); ++i)
    EXPECT_EQ(bits(parse(c[i + 1][2])), bits(runs[0].curve[i].sq_emp_error));

  const Table ft = read_csv(dir / "final_theta.csv");
  ASSERT_EQ(ft.size(), 1u + 3u * 5u);
  EXPECT_EQ(ft[1][0], "fast_diffusion");
  EXPECT_EQ(ft[1][5], double_hex(runs[0].final_theta[0](0)));
  EXPECT_EQ(run_check_script(dir, "--quiet"), 0);

  // Dataset and plot are optional.
  cfg.output.plot = false;
  cfg.output.export_dataset = false;
  const auto ctx2 = fdpe::report::make_report_context(cfg, sc);
  const fs::path dir2 = tmp.path() / "results2";
  const auto files2 = fdpe::report::write_results(dir2, ctx2, runs, &plot_error);
  EXPECT_TRUE(plot_error.empty());
  EXPECT_FALSE(fs::exists(dir2 / "dataset"));
  EXPECT_FALSE(fs::exists(dir2 / "figure1.png"));
  EXPECT_EQ(files2.size(), 5u);
}
