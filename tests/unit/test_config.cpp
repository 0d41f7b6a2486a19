// Unit tests of the YAML configuration layer: presets, defaults, value forms, and the exact
// one-line message of every rejected file in tests/data/config/.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"

namespace fdpe::config {
namespace {

const std::string kDataDir = std::string(FDPE_TEST_DATA_DIR) + "/config";
const std::string kConfigDir = FDPE_CONFIG_DIR;

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string normal(const std::string& p) { return std::filesystem::path(p).lexically_normal().string(); }

/// The message of the ConfigError thrown by f, or "" when nothing is thrown.
template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

std::string parse_error(const std::string& yaml) {
  return error_of([&] { parse_config(yaml, "mem.yaml"); });
}

/// Field-by-field equality of everything except `source`.
void expect_same(const Config& a, const Config& b) {
  EXPECT_EQ(a.swarm.agents, b.swarm.agents);
  EXPECT_EQ(a.swarm.seed, b.swarm.seed);
  EXPECT_EQ(a.swarm.run_id, b.swarm.run_id);

  EXPECT_EQ(a.topology.kind, b.topology.kind);
  EXPECT_EQ(a.topology.radius, b.topology.radius);
  EXPECT_EQ(a.topology.max_attempts, b.topology.max_attempts);
  EXPECT_EQ(a.topology.rule, b.topology.rule);
  EXPECT_EQ(a.topology.edges, b.topology.edges);
  EXPECT_EQ(a.topology.weights, b.topology.weights);
  EXPECT_EQ(a.topology.seed, b.topology.seed);

  EXPECT_EQ(a.scenario.kind, b.scenario.kind);
  EXPECT_EQ(a.scenario.importance, b.scenario.importance);
  EXPECT_EQ(a.scenario.ess_warn_fraction, b.scenario.ess_warn_fraction);
  const core::AuvParams& p = a.scenario.auv;
  const core::AuvParams& q = b.scenario.auv;
  EXPECT_EQ(p.T, q.T);
  EXPECT_EQ(p.N_r, q.N_r);
  EXPECT_EQ(p.I_z, q.I_z);
  EXPECT_EQ(p.N_rdot, q.N_rdot);
  EXPECT_EQ(p.q_heading, q.q_heading);
  EXPECT_EQ(p.r_action, q.r_action);
  EXPECT_EQ(p.gamma, q.gamma);
  EXPECT_EQ(p.y_d, q.y_d);
  EXPECT_EQ(p.gain_sigma, q.gain_sigma);
  EXPECT_EQ(p.noise_sigma, q.noise_sigma);
  EXPECT_EQ(p.heading_range_deg, q.heading_range_deg);
  EXPECT_EQ(p.samples, q.samples);

  EXPECT_EQ(a.algorithm.epochs, b.algorithm.epochs);
  EXPECT_EQ(a.algorithm.minibatch, b.algorithm.minibatch);
  EXPECT_EQ(a.algorithm.eta, b.algorithm.eta);
  EXPECT_EQ(a.algorithm.U, b.algorithm.U);
  EXPECT_EQ(a.algorithm.theta_prior, b.algorithm.theta_prior);
  EXPECT_EQ(a.algorithm.q, b.algorithm.q);
  EXPECT_EQ(a.algorithm.init, b.algorithm.init);
  EXPECT_EQ(a.algorithm.init_scale, b.algorithm.init_scale);
  EXPECT_EQ(a.algorithm.divergence_norm, b.algorithm.divergence_norm);
  ASSERT_EQ(a.algorithm.runs.size(), b.algorithm.runs.size());
  for (std::size_t i = 0; i < a.algorithm.runs.size(); ++i) {
    SCOPED_TRACE("run " + std::to_string(i));
    EXPECT_EQ(a.algorithm.runs[i].name, b.algorithm.runs[i].name);
    EXPECT_EQ(a.algorithm.runs[i].kind, b.algorithm.runs[i].kind);
    EXPECT_EQ(a.algorithm.runs[i].steps.mu_theta, b.algorithm.runs[i].steps.mu_theta);
    EXPECT_EQ(a.algorithm.runs[i].steps.mu_omega, b.algorithm.runs[i].steps.mu_omega);
    EXPECT_EQ(a.algorithm.runs[i].steps.decay, b.algorithm.runs[i].steps.decay);
  }

  EXPECT_EQ(a.output.dir, b.output.dir);
  EXPECT_EQ(a.output.export_dataset, b.output.export_dataset);
  EXPECT_EQ(a.output.plot, b.output.plot);
  EXPECT_EQ(a.output.progress, b.output.progress);

  EXPECT_EQ(a.dds.domain, b.dds.domain);
  EXPECT_EQ(a.dds.profiles_file, b.dds.profiles_file);
  EXPECT_EQ(a.dds.participant_profile, b.dds.participant_profile);
  EXPECT_EQ(a.dds.start_timeout_s, b.dds.start_timeout_s);
  EXPECT_EQ(a.dds.iteration_timeout_s, b.dds.iteration_timeout_s);
  EXPECT_EQ(a.dds.end_timeout_s, b.dds.end_timeout_s);
  EXPECT_EQ(a.dds.log_interval_s, b.dds.log_interval_s);
  EXPECT_EQ(a.dds.liveliness_lease_s, b.dds.liveliness_lease_s);
  EXPECT_EQ(a.dds.heartbeat_ms, b.dds.heartbeat_ms);
  EXPECT_EQ(a.dds.combine_protocol, b.dds.combine_protocol);
  EXPECT_EQ(a.dds.datagen_linger_s, b.dds.datagen_linger_s);
  EXPECT_EQ(a.dds.rejoin_timeout_s, b.dds.rejoin_timeout_s);
  EXPECT_EQ(a.dds.hello_interval_s, b.dds.hello_interval_s);
  EXPECT_EQ(a.dds.resend_after_s, b.dds.resend_after_s);

  EXPECT_EQ(a.agent.state_dir, b.agent.state_dir);
  EXPECT_EQ(a.agent.checkpoint_every_epochs, b.agent.checkpoint_every_epochs);
}

void expect_run(const RunConfig& r, const std::string& name, core::AlgorithmKind kind, double mu_theta, double mu_omega,
                double decay) {
  EXPECT_EQ(r.name, name);
  EXPECT_EQ(r.kind, kind);
  EXPECT_EQ(r.steps.mu_theta, mu_theta);
  EXPECT_EQ(r.steps.mu_omega, mu_omega);
  EXPECT_EQ(r.steps.decay, decay);
}

void expect_default_runs(const std::vector<RunConfig>& runs) {
  ASSERT_EQ(runs.size(), 3u);
  expect_run(runs[0], "fast_diffusion", core::AlgorithmKind::kFastDiffusion, 1.5e-7, 2e-7, 0.0);
  expect_run(runs[1], "gtd2", core::AlgorithmKind::kGtd2, 3.75e-7, 5e-7, 0.06);
  expect_run(runs[2], "alg2", core::AlgorithmKind::kAlg2, 5e-7, 5e-7, 0.06);
}

// Small networks need a larger theta step (see config/small.yaml); the baselines keep the paper's.
void expect_small_network_runs(const std::vector<RunConfig>& runs) {
  ASSERT_EQ(runs.size(), 3u);
  expect_run(runs[0], "fast_diffusion", core::AlgorithmKind::kFastDiffusion, 6e-7, 2e-7, 0.0);
  expect_run(runs[1], "gtd2", core::AlgorithmKind::kGtd2, 3.75e-7, 5e-7, 0.06);
  expect_run(runs[2], "alg2", core::AlgorithmKind::kAlg2, 5e-7, 5e-7, 0.06);
}

// ---- presets and the built-in default --------------------------------------------------------

TEST(ConfigPresets, EveryPresetParses) {
  int presets = 0;
  for (const auto& entry : std::filesystem::directory_iterator(kConfigDir)) {
    if (entry.path().extension() != ".yaml") continue;
    SCOPED_TRACE(entry.path().string());
    EXPECT_NO_THROW(load_config(entry.path().string()));
    ++presets;
  }
  EXPECT_GE(presets, 4);
}

TEST(ConfigPresets, AuvDefault) {
  const Config c = load_config(kConfigDir + "/auv-default.yaml");
  EXPECT_EQ(c.source, kConfigDir + "/auv-default.yaml");
  EXPECT_EQ(c.swarm.agents, 100);
  EXPECT_EQ(c.swarm.seed, 2019u);
  EXPECT_EQ(c.swarm.run_id, "auv-default");
  EXPECT_EQ(c.topology.kind, "random_geometric");
  EXPECT_EQ(c.topology.radius, 0.2);
  EXPECT_EQ(c.topology.rule, core::CombinationRule::kMetropolis);
  EXPECT_TRUE(c.topology.edges.empty());
  EXPECT_EQ(c.scenario.auv.samples, 60);
  EXPECT_EQ(c.scenario.importance, core::ImportanceMode::kOnPolicy);
  EXPECT_EQ(c.algorithm.epochs, 2000);
  EXPECT_EQ(c.algorithm.minibatch, 2);
  EXPECT_EQ(c.algorithm.eta, 1e-4);
  EXPECT_EQ(c.algorithm.U, core::Regulariser::kIdentity);
  EXPECT_FALSE(c.algorithm.q.has_value());
  EXPECT_DOUBLE_EQ(c.q(), 0.01);
  EXPECT_TRUE(c.algorithm.theta_prior.empty());
  expect_default_runs(c.algorithm.runs);
  EXPECT_EQ(c.output.dir, "results/auv-default");
  EXPECT_EQ(c.dds.domain, 0);
  EXPECT_EQ(c.dds.profiles_file, normal(kConfigDir + "/dds/fdpe-profiles.xml"));
}

TEST(ConfigPresets, AuvPaperDiffersOnlyInFastDiffusionSteps) {
  const Config paper = load_config(kConfigDir + "/auv-paper.yaml");
  Config expected = load_config(kConfigDir + "/auv-default.yaml");
  expected.swarm.run_id = "auv-paper";
  expected.output.dir = "results/auv-paper";
  expected.algorithm.runs[0].steps.mu_theta = 3e-7;
  expected.algorithm.runs[0].steps.mu_omega = 4e-7;
  expect_same(paper, expected);
}

TEST(ConfigPresets, Small) {
  const Config c = load_config(kConfigDir + "/small.yaml");
  EXPECT_EQ(c.swarm.agents, 10);
  EXPECT_EQ(c.swarm.run_id, "small");
  EXPECT_EQ(c.topology.radius, 0.5);
  EXPECT_EQ(c.scenario.auv.samples, 60);
  EXPECT_EQ(c.algorithm.minibatch, 2);
  EXPECT_EQ(c.algorithm.epochs, 1000);
  ASSERT_TRUE(c.algorithm.q.has_value());
  EXPECT_EQ(*c.algorithm.q, 0.015);
  expect_small_network_runs(c.algorithm.runs);
  EXPECT_EQ(c.output.dir, "results/small");
  EXPECT_EQ(c.dds.profiles_file, normal(kConfigDir + "/dds/fdpe-profiles.xml"));
}

TEST(ConfigPresets, ExplicitRing) {
  const Config c = load_config(kConfigDir + "/explicit-ring.yaml");
  EXPECT_EQ(c.swarm.agents, 6);
  EXPECT_EQ(c.topology.kind, "explicit");
  const std::vector<std::pair<int, int>> ring = {{0, 1}, {1, 2}, {2, 3}, {3, 4}, {4, 5}, {5, 0}};
  EXPECT_EQ(c.topology.edges, ring);
  EXPECT_TRUE(c.topology.weights.empty());
  EXPECT_EQ(c.topology.rule, core::CombinationRule::kMetropolis);
  expect_small_network_runs(c.algorithm.runs);
}

TEST(ConfigPresets, ExplicitRingWithWeights) {
  const Config c = load_config(kDataDir + "/good-ring-weights.yaml");
  EXPECT_EQ(c.topology.edges.size(), 6u);
  EXPECT_EQ(c.topology.weights, std::vector<double>(6, 0.25));
  // Averaging is allowed here: explicit weights replace the rule and are symmetric.
  EXPECT_EQ(c.topology.rule, core::CombinationRule::kAveraging);
}

TEST(ConfigPresets, DefaultConfigEqualsAuvDefaultYaml) {
  expect_same(default_config(), load_config(kConfigDir + "/auv-default.yaml"));
  EXPECT_EQ(default_config().source, "<built-in auv-default.yaml>");
}

TEST(ConfigPresets, EmbeddedTextIsTheFile) {
  EXPECT_EQ(default_config_text(), read_text(kConfigDir + "/auv-default.yaml"));
}

// ---- defaults and accepted forms ----------------------------------------------------------

TEST(ConfigParse, MinimalFileKeepsStructDefaults) {
  const Config c = parse_config("swarm:\n  agents: 3\n", "mem.yaml");
  Config expected;
  expected.swarm.agents = 3;
  expected.algorithm.runs = default_config().algorithm.runs;
  expect_same(c, expected);
  EXPECT_EQ(c.source, "mem.yaml");
}

TEST(ConfigParse, EmptySectionsAreDefaults) {
  const Config c = parse_config("swarm:\ntopology:\nalgorithm: {}\n", "mem.yaml");
  EXPECT_EQ(c.swarm.agents, 10);
  expect_default_runs(c.algorithm.runs);
}

TEST(ConfigParse, UnusualButValidForms) {
  const Config c = load_config(kDataDir + "/good-forms.yaml");
  EXPECT_EQ(c.swarm.agents, 12);
  EXPECT_EQ(c.swarm.seed, 255u);
  EXPECT_EQ(c.swarm.run_id, "a.b-c_1");
  EXPECT_EQ(c.scenario.auv.samples, 20);
  EXPECT_EQ(c.scenario.auv.gamma, 0.95);
  EXPECT_EQ(c.algorithm.epochs, 1000);
  EXPECT_EQ(c.algorithm.minibatch, 5);
  EXPECT_EQ(c.algorithm.eta, 1e-3);
  EXPECT_EQ(c.algorithm.U, core::Regulariser::kC);
  EXPECT_EQ(c.algorithm.theta_prior, (std::vector<double>{1.0, -2.5, 0.3}));
  ASSERT_TRUE(c.algorithm.q.has_value());
  EXPECT_EQ(*c.algorithm.q, 0.25);
  EXPECT_EQ(c.q(), 0.25);
  EXPECT_EQ(c.algorithm.init, core::InitialPoint::kRandom);
  EXPECT_EQ(c.algorithm.init_scale, 2.0);
  ASSERT_EQ(c.algorithm.runs.size(), 1u);
  expect_run(c.algorithm.runs[0], "alg2", core::AlgorithmKind::kAlg2, 1e-7, 2e-7, 0.0);
  EXPECT_EQ(c.output.dir, "out");
  EXPECT_FALSE(c.output.export_dataset);
  EXPECT_FALSE(c.output.plot);
  EXPECT_FALSE(c.output.progress);
  EXPECT_EQ(c.dds.domain, 232);
  EXPECT_EQ(c.dds.profiles_file, "/etc/fdpe/profiles.xml");  // absolute: kept as written
  EXPECT_EQ(c.dds.participant_profile, "p");
  EXPECT_EQ(c.dds.start_timeout_s, 1.5);
  EXPECT_EQ(c.dds.iteration_timeout_s, 2.0);
  EXPECT_EQ(c.dds.end_timeout_s, 3.0);
  EXPECT_EQ(c.dds.log_interval_s, 0.5);
  EXPECT_EQ(c.dds.liveliness_lease_s, 4.0);
  EXPECT_EQ(c.dds.heartbeat_ms, 50);
  EXPECT_EQ(c.dds.datagen_linger_s, 6.0);
}

TEST(ConfigParse, QAutoIsNullopt) {
  const Config c = parse_config("swarm: {agents: 4}\nalgorithm: {q: auto}\n", "mem.yaml");
  EXPECT_FALSE(c.algorithm.q.has_value());
  EXPECT_DOUBLE_EQ(c.q(), 0.25);
  EXPECT_FALSE(parse_config("algorithm: {q: \"auto\"}\n", "mem.yaml").algorithm.q.has_value());
}

TEST(ConfigParse, ThetaPrior) {
  const Config zeros = parse_config("swarm: {agents: 2}\n", "mem.yaml");
  EXPECT_EQ(zeros.theta_prior(3), Eigen::VectorXd::Zero(3));
  const Config given = parse_config("algorithm: {theta_prior: [-7.1, -1.4, -4.5]}\n", "mem.yaml");
  EXPECT_EQ(given.theta_prior(3), Eigen::Vector3d(-7.1, -1.4, -4.5));
  EXPECT_EQ(error_of([&] { given.theta_prior(4); }),
            "mem.yaml: algorithm.theta_prior must have 4 entries for this scenario (got 3)");
}

TEST(ConfigParse, ProfilesPathResolution) {
  // parse_config has no file, so a relative path stays as written.
  EXPECT_EQ(parse_config("dds: {profiles: dds/p.xml}\n", "x/y.yaml").dds.profiles_file, "dds/p.xml");
  // load_config resolves against the file's folder; empty stays empty.
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("fdpe-config-test-" + std::to_string(::getpid()))).string();
  std::filesystem::create_directories(dir);
  {
    std::ofstream(dir + "/a.yaml") << "dds:\n  profiles: ../q/./p.xml\n";
    std::ofstream(dir + "/b.yaml") << "dds:\n  profiles: ''\n";
  }
  const std::string expected = normal(std::filesystem::path(dir).parent_path().string() + "/q/p.xml");
  EXPECT_EQ(load_config(dir + "/a.yaml").dds.profiles_file, expected);
  EXPECT_EQ(load_config(dir + "/b.yaml").dds.profiles_file, "");
  std::filesystem::remove_all(dir);
}

TEST(ConfigParse, AveragingIsFineWithoutFastDiffusion) {
  const Config c = parse_config(
      "topology: {rule: averaging}\n"
      "algorithm:\n  runs:\n    - {algorithm: gtd2, mu_theta: 1e-7, mu_omega: 1e-7}\n",
      "mem.yaml");
  EXPECT_EQ(c.topology.rule, core::CombinationRule::kAveraging);
}

TEST(ConfigParse, KindNamesRunsByDefault) {
  const Config c = parse_config(
      "algorithm:\n  runs:\n"
      "    - {algorithm: gtd2, mu_theta: 1e-7, mu_omega: 1e-7}\n"
      "    - {name: gtd2-fast, algorithm: gtd2, mu_theta: 2e-7, mu_omega: 2e-7, decay: 0.1}\n",
      "mem.yaml");
  ASSERT_EQ(c.algorithm.runs.size(), 2u);
  expect_run(c.algorithm.runs[0], "gtd2", core::AlgorithmKind::kGtd2, 1e-7, 1e-7, 0.0);
  expect_run(c.algorithm.runs[1], "gtd2-fast", core::AlgorithmKind::kGtd2, 2e-7, 2e-7, 0.1);
}

// ---- errors ----------------------------------------------------------------------------------

TEST(ConfigErrors, UnreadableFile) {
  const std::string missing = kDataDir + "/does-not-exist.yaml";
  EXPECT_EQ(error_of([&] { load_config(missing); }), missing + ": cannot read config file (No such file or directory)");
  EXPECT_EQ(error_of([&] { load_config(kDataDir); }), kDataDir + ": cannot read config file (Is a directory)");
}

TEST(ConfigErrors, InMemory) {
  EXPECT_EQ(parse_error(""),
            "mem.yaml:1: config is empty (expected a mapping with the sections swarm, topology, "
            "scenario, algorithm, output, agent, dds)");
  EXPECT_EQ(parse_error("swarm: {agents: 0}\n"), "mem.yaml:1: swarm.agents must be >= 1 (got 0)");
  EXPECT_EQ(parse_error("swarm:\n  agents: 99999999999\n"),
            "mem.yaml:2: swarm.agents must be <= 2147483647 (got 99999999999)");
  EXPECT_EQ(parse_error("algorithm: {epochs: 1e30}\n"),
            "mem.yaml:1: algorithm.epochs must be <= 9223372036854775807 (got 1e30)");
  EXPECT_EQ(parse_error("algorithm: {epochs: -99999999999999999999}\n"),
            "mem.yaml:1: algorithm.epochs must be >= 1 (got -99999999999999999999)");
  EXPECT_EQ(parse_error("dds: {domain: -1}\n"), "mem.yaml:1: dds.domain must be in 0..232 (got -1)");
  EXPECT_EQ(parse_error("swarm: {seed: 18446744073709551616}\n"),
            "mem.yaml:1: swarm.seed must be in 0..18446744073709551615 (got 18446744073709551616)");
  EXPECT_EQ(parse_config("swarm: {seed: 18446744073709551615}\n", "m").swarm.seed, 18446744073709551615u);
  EXPECT_EQ(parse_error("swarm: {seed: 1.5}\n"), "mem.yaml:1: swarm.seed must be an integer (got 1.5)");
  EXPECT_EQ(parse_error("algorithm: {eta: 1e999}\n"),
            "mem.yaml:1: algorithm.eta is out of the range of a double (got 1e999)");
  EXPECT_EQ(parse_error("algorithm: {eta: [1]}\n"), "mem.yaml:1: algorithm.eta must be a number (got a list)");
  EXPECT_EQ(parse_error("algorithm: {eta: }\n"), "mem.yaml:1: algorithm.eta must be a number (got null)");
  EXPECT_EQ(parse_error("algorithm: {q: 0}\n"), "mem.yaml:1: algorithm.q must be > 0 (got 0)");
  EXPECT_EQ(parse_error("algorithm: {init: ones}\n"),
            "mem.yaml:1: algorithm.init must be one of zeros, random (got 'ones')");
  EXPECT_EQ(parse_error("algorithm: {U: X}\n"), "mem.yaml:1: algorithm.U must be one of identity, C (got 'X')");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: td, mu_theta: 1, mu_omega: 1}\n"),
            "mem.yaml:3: algorithm.runs[0].algorithm must be one of fast_diffusion, gtd2, alg2 (got 'td')");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: gtd2, mu_theta: 1, mu_omega: 1, decay: -0.5}\n"),
            "mem.yaml:3: algorithm.runs[0].decay must be >= 0 (got -0.5)");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - gtd2\n"),
            "mem.yaml:3: algorithm.runs[0] must be a mapping (got 'gtd2')");
  EXPECT_EQ(parse_error("scenario: {ess_warn_fraction: 1.5}\n"),
            "mem.yaml:1: scenario.ess_warn_fraction must be in (0, 1] (got 1.5)");
  EXPECT_EQ(parse_error("output: {dir: ''}\n"), "mem.yaml:1: output.dir must not be empty (got '')");
  EXPECT_EQ(parse_error("swarm: {run_id: ''}\n"), "mem.yaml:1: swarm.run_id must not be empty (got '')");
  EXPECT_EQ(parse_error("topology: {max_attempts: 0}\n"), "mem.yaml:1: topology.max_attempts must be >= 1 (got 0)");
  EXPECT_EQ(parse_error("topology: {kind: explicit, seed: 3, edges: [[0, 1]]}\nswarm: {agents: 2}\n"),
            "mem.yaml:1: topology.seed is only allowed when topology.kind is random_geometric (got explicit)");
  EXPECT_EQ(parse_error("topology: {seed: -1}\n"), "mem.yaml:1: topology.seed must be >= 0 (got -1)");
  EXPECT_EQ(parse_error("topology: {kind: ring}\n"),
            "mem.yaml:1: topology.kind must be one of random_geometric, explicit (got 'ring')");
}

struct BadFile {
  const char* file;
  const char* message;  ///< everything after "<dir>/<file>:"
};

void PrintTo(const BadFile& b, std::ostream* os) { *os << b.file; }

class ConfigBadFile : public ::testing::TestWithParam<BadFile> {};

TEST_P(ConfigBadFile, FailsWithExactMessage) {
  const std::string path = kDataDir + "/" + GetParam().file;
  EXPECT_EQ(error_of([&] { load_config(path); }), path + ":" + GetParam().message);
  // The same text parsed from memory names the given source instead.
  EXPECT_EQ(error_of([&] { parse_config(read_text(path), GetParam().file); }),
            std::string(GetParam().file) + ":" + GetParam().message);
}

const BadFile kBadFiles[] = {
    {"syntax-error.yaml", "7: YAML syntax error: end of sequence flow not found"},
    {"unknown-section.yaml",
     "4: algoritm is not a known key (allowed: swarm, topology, scenario, algorithm, output, agent, dds)"},
    {"unknown-run-key.yaml",
     "6: algorithm.runs[0].mu_thta is not a known key (allowed: name, algorithm, mu_theta, mu_omega, decay)"},
    {"negative-step.yaml", "14: algorithm.runs[0].mu_theta must be > 0 (got -1e-07)"},
    {"string-number.yaml", "3: algorithm.eta must be a number (got 'abc')"},
    {"quoted-number.yaml", "3: topology.radius must be a number, not a quoted string (got '0.2')"},
    {"fractional-int.yaml", "2: algorithm.epochs must be an integer (got 2.5)"},
    {"minibatch-divide.yaml", "5: algorithm.minibatch must divide scenario.samples (got minibatch 7, samples 60)"},
    {"averaging-fast-diffusion.yaml",
     "6: topology.rule must not be averaging with the default runs, which include fast_diffusion: averaging rule "
     "is not symmetric; fast_diffusion needs a symmetric combination matrix (got averaging)"},
    {"edges-random-geometric.yaml",
     "7: topology.edges is only allowed when topology.kind is explicit (got random_geometric)"},
    {"weights-random-geometric.yaml",
     "3: topology.weights is only allowed when topology.kind is explicit (got random_geometric)"},
    {"explicit-missing-edges.yaml", "4: topology.edges is required when topology.kind is explicit"},
    {"edge-id-range.yaml", "8: topology.edges[2][1] must be an agent id in 0..3 for swarm.agents 4 (got 4)"},
    {"edge-duplicate.yaml", "9: topology.edges[3] repeats topology.edges[0] (got [1, 0])"},
    {"edge-self-loop.yaml", "5: topology.edges[1] must join two different agents (got [2, 2])"},
    {"edge-not-pair.yaml", "6: topology.edges[0] must be a pair [a, b] of agent ids (got 3 entries)"},
    {"edges-disconnected.yaml", "6: topology.edges must connect all 4 agents (got no path from agent 0 to agent 2)"},
    {"weights-count.yaml", "6: topology.weights must have one entry per edge (4 edges) (got 3 entries)"},
    {"weight-range.yaml", "8: topology.weights[1] must be in (0, 1) (got 1.5)"},
    {"weights-row-sum.yaml",
     "7: topology.weights of the edges of agent 0 must sum to <= 1 (the rest is its self weight) (got 1.25)"},
    {"run-missing-algorithm.yaml", "6: algorithm.runs[1].algorithm is required (fast_diffusion, gtd2 or alg2)"},
    {"run-missing-step.yaml", "3: algorithm.runs[0].mu_omega is required (a step size > 0, or auto)"},
    {"run-duplicate-name.yaml",
     "10: algorithm.runs[2].name must be unique: algorithm.runs[0] has the same name (got 'fd')"},
    {"run-default-name-clash.yaml",
     "8: algorithm.runs[1].name must be unique: the default name (the algorithm) is taken by algorithm.runs[0]; "
     "give each run a name (got 'gtd2')"},
    {"runs-empty.yaml", "2: algorithm.runs must be a non-empty list of runs (got an empty list)"},
    {"theta-prior-length.yaml", "2: algorithm.theta_prior must have exactly 3 entries for scenario auv_lqr (got 2)"},
    {"q-string.yaml", "2: algorithm.q must be a number > 0 or auto (got 'fast')"},
    {"non-finite.yaml", "2: algorithm.divergence_norm must be a finite number (got .inf)"},
    {"divergence-growth.yaml", "2: algorithm.divergence_growth must be a number > 1 (got 1)"},
    {"domain-range.yaml", "2: dds.domain must be in 0..232 (got 233)"},
    {"heartbeat-zero.yaml", "3: dds.heartbeat_ms must be >= 1 (got 0)"},
    {"timeout-null.yaml", "2: dds.iteration_timeout_s must be a number (got null)"},
    {"run-id-chars.yaml", "2: swarm.run_id must use only letters, digits, '_', '.' and '-' (got 'my run')"},
    {"agents-word.yaml", "2: swarm.agents must be an integer (got 'ten')"},
    {"seed-negative.yaml", "2: swarm.seed must be >= 0 (got -1)"},
    {"duplicate-key.yaml", "4: swarm.agents is given twice (first at line 2)"},
    {"section-not-mapping.yaml", "1: swarm must be a mapping (got '10')"},
    {"gamma-range.yaml", "4: scenario.auv.gamma must be in (0, 1) (got 1)"},
    {"inertia.yaml",
     "3: scenario.auv.I_z must be greater than scenario.auv.N_rdot (the effective inertia I_z - N_rdot must be > 0) "
     "(got I_z 0.5, N_rdot 0.7)"},
    {"scenario-kind.yaml", "2: scenario.kind must be one of auv_lqr, finite_mdp, dataset (got 'cartpole')"},
    {"dataset-extension.yaml",
     "5: scenario.dataset.path has no .csv, .h5 or .hdf5 extension: say which it is with scenario.dataset.format (csv or hdf5) (got 'a-{id}.parquet')"},
    {"dataset-h5-column.yaml",
     "7: scenario.dataset.reward is a CSV column: an HDF5 file has the Minari episode layout (docs/datasets.md) (got hdf5)"},
    {"dataset-h5-state-dim.yaml",
     "4: scenario.dataset.state_dim is required for an HDF5 file (the dimension of its observations)"},
    {"dataset-minibatch.yaml",
     "6: algorithm.minibatch is not used by scenario.kind dataset: the agents' logs differ in length, so an epoch is given as algorithm.iterations minibatches instead (got dataset)"},
    {"dataset-next-state.yaml",
     "7: scenario.dataset.next_state must name as many columns as scenario.dataset.state (2) (got 1 columns)"},
    {"dataset-no-gamma.yaml",
     "4: scenario.dataset.gamma is required (the discount factor, in (0, 1))"},
    {"dataset-no-iterations.yaml",
     "1: algorithm.iterations is required for scenario.kind dataset: J, the minibatches of an epoch (the same on every agent; an agent with N transitions splits them into J minibatches of about N / J)"},
    {"dataset-samples.yaml",
     "3: scenario.samples is not used by scenario.kind dataset: each agent has the transitions of its file (got dataset)"},
    {"features-param.yaml",
     "3: scenario.features.degree is not a parameter of the quadratic features (got quadratic)"},
    {"features-too-many.yaml",
     "3: scenario.features.kind polynomial gives more than 512 features here: a combine vector holds 2M <= 1024 values"},
    {"fleet-agent-column.yaml",
     "5: scenario.dataset.agent_column is required for a fleet file (scenario.dataset.path has no {id}): the column naming each row's agent (got 'fleet.csv')"},
    {"iterations-auv.yaml",
     "2: algorithm.iterations is only used by scenario.kind dataset (auv_lqr has J = scenario.samples / algorithm.minibatch) (got auv_lqr)"},
    {"target-deterministic.yaml",
     "11: scenario.dataset.target_policy.covariance must be positive definite: a deterministic target over continuous actions (a zero or singular covariance) has no density, so no importance ratio pi(a|s) / mu(a|s) exists; give the target some action noise, or evaluate from on-policy logs (scenario.dataset.weights: on_policy)"},
    {"target-table.yaml",
     "10: scenario.dataset.target_policy.probabilities[1] must sum to 1, got 0.9"},
    {"tolerance-decay.yaml",
     "2: algorithm.tolerance needs constant steps, but algorithm.runs[1] (gtd2) decays its steps (decay 0.06): with decaying steps a small change is not convergence; give that run decay: 0 or drop algorithm.tolerance (got 1e-06)"},
    {"mdp-tiles.yaml", "5: scenario.mdp.features must divide scenario.mdp.states for tiles (got features 5, states 24)"},
    {"mdp-under-auv.yaml", "3: scenario.mdp is only allowed when scenario.kind is finite_mdp (got auv_lqr)"},
    {"mdp-importance.yaml",
     "3: scenario.importance is only allowed when scenario.kind is auv_lqr (finite_mdp always uses the exact weights) "
     "(got 'exact')"},
    {"mdp-episodes.yaml",
     "3: scenario.samples must be a multiple of scenario.mdp.episode_length (an agent's data is whole episodes) (got "
     "samples 62, episode_length 4)"},
    {"importance-unknown.yaml", "2: scenario.importance must be one of on_policy, exact (got 'weighted')"},
    {"samples-zero.yaml", "2: scenario.samples must be >= 1 (got 0)"},
    {"unknown-rule.yaml",
     "2: topology.rule must be one of metropolis, laplacian, max_degree, averaging (got 'uniform')"},
    {"bad-bool.yaml", "3: output.plot must be true or false (got 'maybe')"},
    {"top-level-list.yaml",
     "1: config must be a mapping with the sections swarm, topology, scenario, algorithm, output, agent, dds (got a list)"},
    {"empty.yaml",
     "1: config is empty (expected a mapping with the sections swarm, topology, scenario, algorithm, output, agent, dds)"},
    {"multi-document.yaml", "4: config must be a single YAML document (got 2 documents)"},
    // fuzz_config's finding (docs/fuzzing.md): yaml-cpp 0.7's LoadAll loops on it until memory runs out.
    {"stray-comma.yaml", "3: YAML syntax error: no YAML node can start here"},
};

std::string bad_file_name(const ::testing::TestParamInfo<BadFile>& info) {
  std::string name = info.param.file;
  name = name.substr(0, name.find('.'));
  for (char& c : name)
    if (c == '-') c = '_';
  return name;
}

INSTANTIATE_TEST_SUITE_P(ConfigBadFiles, ConfigBadFile, ::testing::ValuesIn(kBadFiles), bad_file_name);

TEST(ConfigFiles, DdsServicesRefuseAMissingProfilesFileButLoadingDoesNot) {
  const auto dir = std::filesystem::temp_directory_path() / ("fdpe-cfg-profiles-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto yaml = (dir / "swarm.yaml").string();
  std::ofstream(yaml) << "swarm: {agents: 2}\ndds:\n  profiles: no-such.xml\n";
  const Config c = load_config(yaml);  // a config may name a file of another host or container
  EXPECT_EQ(error_of([&] { check_dds_files(c); }),
            yaml + ": dds.profiles " + (dir / "no-such.xml").string() + " is not a readable file");
  std::ofstream((dir / "no-such.xml").string()) << "<dds/>\n";
  EXPECT_NO_THROW(check_dds_files(c));
  EXPECT_NO_THROW(check_dds_files(parse_config("swarm: {agents: 2}\n", "mem.yaml")));  // no profiles: built-in QoS
  std::filesystem::remove_all(dir);
}

TEST(ConfigBadFilesCoverage, EveryBadFileIsChecked) {
  // Every tests/data/config/*.yaml except good-* must appear in kBadFiles.
  std::vector<std::string> listed;
  for (const BadFile& b : kBadFiles) listed.emplace_back(b.file);
  for (const auto& entry : std::filesystem::directory_iterator(kDataDir)) {
    const std::string name = entry.path().filename().string();
    if (entry.path().extension() != ".yaml" || name.rfind("good-", 0) == 0) continue;
    EXPECT_NE(std::find(listed.begin(), listed.end(), name), listed.end()) << name << " has no expected message";
  }
  EXPECT_GE(listed.size(), 12u);
}


// ---- agent: section, the new dds fields, canonical text ------------------------------------

TEST(ConfigAgent, StateDirAndCheckpointIntervalParse) {
  const Config d = parse_config("swarm: {agents: 2}\n", "mem.yaml");
  EXPECT_EQ(d.agent.state_dir, "");
  EXPECT_EQ(d.agent.checkpoint_every_epochs, 1);
  EXPECT_EQ(d.agent.checkpoint_max_rounds, 1000);
  const Config c = parse_config(
      "swarm: {agents: 2}\n"
      "agent:\n"
      "  state_dir: /var/lib/fdpe/agent-{id}\n"
      "  checkpoint_every_epochs: 25\n"
      "  checkpoint_max_rounds: 64\n",
      "mem.yaml");
  EXPECT_EQ(c.agent.state_dir, "/var/lib/fdpe/agent-{id}");
  EXPECT_EQ(c.agent.checkpoint_every_epochs, 25);
  EXPECT_EQ(c.agent.checkpoint_max_rounds, 64);
  EXPECT_EQ(parse_config("agent: {checkpoint_every_epochs: 1e3}\n", "mem.yaml").agent.checkpoint_every_epochs, 1000);
  EXPECT_EQ(parse_config("agent:\n", "mem.yaml").agent.checkpoint_every_epochs, 1);  // empty section: defaults
}

TEST(ConfigAgent, Errors) {
  EXPECT_EQ(parse_error("swarm: {agents: 2}\nagent:\n  state_dir: /tmp/s\n  checkpoint_every_epochs: 0\n"),
            "mem.yaml:4: agent.checkpoint_every_epochs must be >= 1 (got 0)");
  EXPECT_EQ(parse_error("agent: {checkpoint_every_epochs: -3}\n"),
            "mem.yaml:1: agent.checkpoint_every_epochs must be >= 1 (got -3)");
  EXPECT_EQ(parse_error("agent: {checkpoint_every_epochs: 2.5}\n"),
            "mem.yaml:1: agent.checkpoint_every_epochs must be an integer (got 2.5)");
  EXPECT_EQ(parse_error("agent: {checkpoint_every_epochs: often}\n"),
            "mem.yaml:1: agent.checkpoint_every_epochs must be an integer (got 'often')");
  EXPECT_EQ(parse_error("agent: {checkpoint_max_rounds: 0}\n"), "mem.yaml:1: agent.checkpoint_max_rounds must be >= 1 (got 0)");
  EXPECT_EQ(parse_error("agent:\n  state_dir: ''\n"), "mem.yaml:2: agent.state_dir must not be empty (got '')");
  EXPECT_EQ(parse_error("agent:\n  state_dir: [a]\n"), "mem.yaml:2: agent.state_dir must be a string (got a list)");
  EXPECT_EQ(parse_error("swarm: {agents: 2}\nagent:\n  checkpoint_every: 5\n"),
            "mem.yaml:3: agent.checkpoint_every is not a known key (allowed: state_dir, checkpoint_every_epochs, checkpoint_max_rounds, epoch_log_interval_s)");
  EXPECT_EQ(parse_error("agent: 5\n"), "mem.yaml:1: agent must be a mapping (got '5')");
}

TEST(ConfigDds, NewFieldsParseWithTheirDefaults) {
  const Config d = parse_config("swarm: {agents: 2}\n", "mem.yaml");
  EXPECT_EQ(d.dds.rejoin_timeout_s, 60.0);
  EXPECT_EQ(d.dds.hello_interval_s, 0.5);
  EXPECT_EQ(d.dds.resend_after_s, 1.0);
  const Config c = parse_config(
      "dds:\n"
      "  rejoin_timeout_s: 12.5\n"
      "  hello_interval_s: 0.25\n"
      "  resend_after_s: 2\n",
      "mem.yaml");
  EXPECT_EQ(c.dds.rejoin_timeout_s, 12.5);
  EXPECT_EQ(c.dds.hello_interval_s, 0.25);
  EXPECT_EQ(c.dds.resend_after_s, 2.0);
  EXPECT_EQ(c.dds.iteration_timeout_s, 30.0);  // untouched
  EXPECT_EQ(parse_error("dds: {rejoin_timeout_s: 0}\n"), "mem.yaml:1: dds.rejoin_timeout_s must be > 0 (got 0)");
  EXPECT_EQ(parse_error("dds:\n  hello_interval_s: -0.5\n"), "mem.yaml:2: dds.hello_interval_s must be > 0 (got -0.5)");
  EXPECT_EQ(parse_error("dds: {resend_after_s: soon}\n"), "mem.yaml:1: dds.resend_after_s must be a number (got 'soon')");
  EXPECT_EQ(parse_error("dds: {resend_after_s: .inf}\n"),
            "mem.yaml:1: dds.resend_after_s must be a finite number (got .inf)");
}

TEST(ConfigDds, CombineProtocolIsReliableByDefaultAndLockstepOnRequest) {
  using P = fdpe::config::DdsConfig::CombineProtocol;
  EXPECT_EQ(parse_config("swarm: {agents: 2}\n", "mem.yaml").dds.combine_protocol, P::kReliable);
  EXPECT_EQ(parse_config("dds: {combine_protocol: lockstep}\n", "mem.yaml").dds.combine_protocol, P::kLockstep);
  EXPECT_EQ(parse_config("dds: {combine_protocol: reliable}\n", "mem.yaml").dds.combine_protocol, P::kReliable);
  EXPECT_EQ(parse_error("dds:\n  combine_protocol: best_effort\n"),
            "mem.yaml:2: dds.combine_protocol must be one of reliable, lockstep (got 'best_effort')");
}

TEST(ConfigDds, IterationTimeoutMustCoverFourHelloIntervals) {
  EXPECT_EQ(parse_error("dds:\n  iteration_timeout_s: 1.5\n  hello_interval_s: 0.5\n"),
            "mem.yaml:2: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 1.5 with "
            "hello_interval_s 0.5)");
  EXPECT_EQ(parse_error("dds: {iteration_timeout_s: 1.9999999, hello_interval_s: 0.5}\n"),
            "mem.yaml:1: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 1.9999999 with "
            "hello_interval_s 0.5)");
  // Exactly 4x is fine; so are the defaults (30 and 0.5).
  EXPECT_EQ(parse_config("dds: {iteration_timeout_s: 2, hello_interval_s: 0.5}\n", "m").dds.iteration_timeout_s, 2.0);
  EXPECT_EQ(parse_config("dds: {domain: 1}\n", "m").dds.hello_interval_s, 0.5);
  // The rule holds against the default of the field not written.
  EXPECT_EQ(parse_config("dds: {hello_interval_s: 7.5}\n", "m").dds.hello_interval_s, 7.5);
  EXPECT_EQ(parse_error("dds: {hello_interval_s: 7.6}\n"),
            "mem.yaml:1: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 30 with "
            "hello_interval_s 7.6)");
  EXPECT_EQ(parse_error("dds: {iteration_timeout_s: 1}\n"),
            "mem.yaml:1: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 1 with "
            "hello_interval_s 0.5)");
}

TEST(ConfigDds, IterationTimeoutRuleNamesTheLineOfAGivenField) {
  // Like every other error (e.g. scenario.auv.I_z, which points at N_rdot when only that is
  // given), the line is that of a field the rule is about, not of whatever key comes first in
  // the dds block.
  EXPECT_EQ(parse_error("swarm: {agents: 2}\ndds:\n  domain: 3\n  heartbeat_ms: 20\n  iteration_timeout_s: 1.5\n"),
            "mem.yaml:5: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 1.5 with "
            "hello_interval_s 0.5)");
  EXPECT_EQ(parse_error("swarm: {agents: 2}\ndds:\n  domain: 3\n  hello_interval_s: 10\n"),
            "mem.yaml:4: dds.iteration_timeout_s must be at least 4 x dds.hello_interval_s (got 30 with "
            "hello_interval_s 10)");
}

TEST(ConfigDds, NetworkFieldsParseAndBadValuesNameTheField) {
  const Config c = parse_config(
      "dds:\n  interfaces: all\n  discovery_servers: [\"10.77.0.254:11811\", 10.0.0.2]\n  announce_period_s: 0.5\n",
      "mem.yaml");
  EXPECT_EQ(c.dds.interfaces, DdsConfig::Interfaces::kAll);
  EXPECT_EQ(c.dds.discovery_servers, (std::vector<std::string>{"10.77.0.254:11811", "10.0.0.2"}));
  EXPECT_EQ(c.dds.announce_period_s, 0.5);
  const Config d = parse_config("swarm: {agents: 2}\n", "mem.yaml");
  EXPECT_EQ(d.dds.interfaces, DdsConfig::Interfaces::kLoopback);
  EXPECT_TRUE(d.dds.discovery_servers.empty());
  EXPECT_EQ(d.dds.announce_period_s, 2.0);
  EXPECT_EQ(parse_error("dds:\n  interfaces: eth0\n"), "mem.yaml:2: dds.interfaces must be one of loopback, all (got 'eth0')");
  EXPECT_EQ(parse_error("dds:\n  discovery_servers: [\"10.77.0.1:11811\", \"robot-3:11811\"]\n"),
            "mem.yaml:2: dds.discovery_servers[1] must be an IPv4 address, optionally with :port (1..65535) (got "
            "'robot-3:11811')");
  EXPECT_EQ(parse_error("dds:\n  discovery_servers: [\"10.77.0.1:70000\"]\n"),
            "mem.yaml:2: dds.discovery_servers[0] must be an IPv4 address, optionally with :port (1..65535) (got "
            "'10.77.0.1:70000')");
  EXPECT_EQ(parse_error("dds:\n  discovery_servers: 10.77.0.1\n"),
            "mem.yaml:2: dds.discovery_servers must be a list of Discovery Server addresses (IPv4 or IPv4:port) (got "
            "'10.77.0.1')");
  EXPECT_EQ(parse_error("dds:\n  announce_period_s: 0\n"), "mem.yaml:2: dds.announce_period_s must be > 0 (got 0)");
}

// Sizes the DDS messages cannot carry are refused at load, with the line and what they would cost
// (not a std::bad_alloc or a thrashing host later).
TEST(ConfigLimits, SizesBeyondTheWireBoundsAreRefusedAtTheirLineWithAnEstimate) {
  EXPECT_EQ(parse_error("swarm:\n  seed: 1\n  agents: 100000000\n"),
            "mem.yaml:3: swarm.agents must be at most 1024: the DDS topics hold 1024 agents (this swarm would need "
            "about 142 PiB) (got 100000000)");
  EXPECT_EQ(parse_error("scenario:\n  samples: 2000000000\nalgorithm: {minibatch: 1}\n"),
            "mem.yaml:2: scenario.samples must be at most 100000: a trajectory message holds 200000 state values, 2 "
            "per transition for auv_lqr (this swarm would need about 6.0 TiB) (got 2000000000)");
  EXPECT_EQ(parse_error("scenario:\n  kind: finite_mdp\n  mdp:\n    states: 2048\n    features: 1024\n"),
            "mem.yaml:5: scenario.mdp.features must be at most 512: a combine vector holds 2M <= 1024 values (got 1024)");
  EXPECT_EQ(parse_error("swarm:\n  run_id: " + std::string(65, 'r') + "\n"),
            "mem.yaml:2: swarm.run_id must be at most 64 characters (the DDS messages' bound) (got 65 characters)");
  // The largest sizes the wire carries still load.
  const Config c = parse_config("swarm: {agents: 1024, run_id: " + std::string(64, 'r') +
                                    "}\nscenario: {samples: 100000}\nalgorithm: {minibatch: 1}\n",
                                "mem.yaml");
  EXPECT_EQ(c.swarm.agents, 1024);
  EXPECT_EQ(format_bytes(estimate_memory(10, 60).simulator_bytes), "194 KiB");  // 10 x 60 x 328 B + 2 x 100 x 8 B
  EXPECT_EQ(format_bytes(1536.0 * 1024 * 1024), "1.5 GiB");
}

TEST(ConfigAgent, StateDirOf) {
  // Default: <output.dir>/state/agent-<id>.
  EXPECT_EQ(state_dir_of(parse_config("swarm: {agents: 2}\n", "m"), 0), "results/state/agent-0");
  const Config out = parse_config("output: {dir: runs/x}\n", "m");
  EXPECT_EQ(state_dir_of(out, 3), "runs/x/state/agent-3");
  EXPECT_EQ(state_dir_of(out, 12), "runs/x/state/agent-12");
  // Every "{id}" is replaced.
  const Config given = parse_config("agent: {state_dir: '/var/lib/fdpe/{id}/ckpt-{id}'}\n", "m");
  EXPECT_EQ(state_dir_of(given, 7), "/var/lib/fdpe/7/ckpt-7");
  EXPECT_EQ(state_dir_of(given, 123), "/var/lib/fdpe/123/ckpt-123");
  EXPECT_EQ(given.agent.state_dir, "/var/lib/fdpe/{id}/ckpt-{id}");  // the config keeps the pattern
  // Without "{id}" the path is used as written.
  EXPECT_EQ(state_dir_of(parse_config("agent: {state_dir: /srv/fdpe}\n", "m"), 4), "/srv/fdpe");
  // A state_dir overrides output.dir.
  EXPECT_EQ(state_dir_of(parse_config("output: {dir: o}\nagent: {state_dir: 's-{id}'}\n", "m"), 2), "s-2");
}

const std::string kCanonicalBase =
    "# a swarm for canonical_text\n"
    "swarm: {agents: 4, seed: 11, run_id: canon}\n"
    "topology: {radius: 0.6}\n"
    "algorithm:\n"
    "  epochs: 5\n"
    "  runs:\n"
    "    - {algorithm: fast_diffusion, mu_theta: 6.0e-7, mu_omega: 2.0e-7}\n"
    "    - {algorithm: gtd2, mu_theta: 3.75e-7, mu_omega: 5.0e-7, decay: 0.06}\n"
    "agent: {checkpoint_every_epochs: 2}\n"
    "output: {dir: a}\n"
    "dds: {domain: 1}\n";

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

TEST(ConfigCanonical, IgnoresOutputDdsStateDirAndComments) {
  const std::string base = canonical_text(parse_config(kCanonicalBase, "a.yaml"));
  const std::string other =
      "swarm:            # other comments, block style\n"
      "  agents: 4\n"
      "  seed: 11\n"
      "  run_id: canon\n"
      "topology:\n"
      "  radius: 0.6     # the same radius\n"
      "algorithm:\n"
      "  epochs: 5\n"
      "  runs:\n"
      "    - {algorithm: fast_diffusion, mu_theta: 6.0e-7, mu_omega: 2.0e-7}\n"
      "    - {algorithm: gtd2, mu_theta: 3.75e-7, mu_omega: 5.0e-7, decay: 0.06}\n"
      "agent: {checkpoint_every_epochs: 2, state_dir: '/x/{id}'}\n"
      "output: {dir: b, plot: false, export: false, progress: false}\n"
      "dds:\n"
      "  domain: 7\n"
      "  profiles: p.xml\n"
      "  start_timeout_s: 9\n"
      "  iteration_timeout_s: 99\n"
      "  end_timeout_s: 8\n"
      "  rejoin_timeout_s: 5\n"
      "  hello_interval_s: 1\n"
      "  resend_after_s: 3\n"
      "  log_interval_s: 4\n"
      "  liveliness_lease_s: 2\n"
      "  heartbeat_ms: 77\n"
      "  datagen_linger_s: 1\n";
  EXPECT_EQ(canonical_text(parse_config(other, "b.yaml")), base);
  // Without output and dds at all, too.
  EXPECT_EQ(canonical_text(parse_config(replaced(replaced(kCanonicalBase, "output: {dir: a}\n", ""), "dds: {domain: 1}\n", ""),
                                        "c.yaml")),
            base);
  // Its form: "path=value" lines, doubles in hex floating point, no output or DDS settings.
  EXPECT_EQ(base.back(), '\n');
  EXPECT_NE(base.find("\nswarm.seed=11\n"), std::string::npos) << base;
  EXPECT_NE(base.find("\ntopology.radius=0x1.3333333333333p-1\n"), std::string::npos) << base;
  EXPECT_NE(base.find("\nagent.checkpoint_every_epochs=2\n"), std::string::npos) << base;
  EXPECT_EQ(base.find("dds"), std::string::npos) << base;
  EXPECT_EQ(base.find("output"), std::string::npos) << base;
  EXPECT_EQ(base.find("state_dir"), std::string::npos) << base;
}

TEST(ConfigCanonical, ChangesWithEveryFieldThatDeterminesTheBits) {
  const std::string base = canonical_text(parse_config(kCanonicalBase, "a.yaml"));
  struct Change {
    const char* what;
    const char* from;
    const char* to;
  };
  const Change changes[] = {
      {"swarm.seed", "seed: 11", "seed: 12"},
      {"topology.radius", "radius: 0.6", "radius: 0.61"},
      // The next double after 6e-7: a change no decimal printing with fewer digits would show.
      {"algorithm.runs[0].mu_theta", "mu_theta: 6.0e-7", "mu_theta: 6.000000000000001e-7"},
      {"agent.checkpoint_every_epochs", "checkpoint_every_epochs: 2", "checkpoint_every_epochs: 3"},
      {"agent.checkpoint_max_rounds", "checkpoint_every_epochs: 2", "checkpoint_every_epochs: 2, checkpoint_max_rounds: 7"},
  };
  for (const Change& c : changes) {
    SCOPED_TRACE(c.what);
    const Config changed = parse_config(replaced(kCanonicalBase, c.from, c.to), "a.yaml");
    EXPECT_NE(canonical_text(changed), base);
  }
  // A cap that does not bind (2 epochs of J = 30 rounds is below it) changes nothing, so neither
  // the fingerprint: state directories and swarms from before the cap existed stay valid.
  EXPECT_EQ(canonical_text(parse_config(replaced(kCanonicalBase, "checkpoint_every_epochs: 2",
                                                 "checkpoint_every_epochs: 2, checkpoint_max_rounds: 60"),
                                        "a.yaml")),
            base);
  EXPECT_EQ(base.find("checkpoint_max_rounds"), std::string::npos) << base;
  // The mu_theta change really is one double further.
  const Config a = parse_config(kCanonicalBase, "a.yaml");
  const Config b = parse_config(replaced(kCanonicalBase, "mu_theta: 6.0e-7", "mu_theta: 6.000000000000001e-7"), "a.yaml");
  EXPECT_NE(a.algorithm.runs[0].steps.mu_theta, b.algorithm.runs[0].steps.mu_theta);
  // A struct changed in code (not read from a file) is covered as well.
  Config s = a;
  s.agent.checkpoint_every_epochs = 4;
  EXPECT_NE(canonical_text(s), base);
  s = a;
  s.output.dir = "elsewhere";
  s.dds.domain = 200;
  s.agent.state_dir = "/y";
  s.source = "z.yaml";
  EXPECT_EQ(canonical_text(s), base);
}

TEST(ConfigDds, SecurityIsUnsetOffOrAFolderResolvedAgainstTheFile) {
  using S = fdpe::config::DdsConfig::Security;
  EXPECT_EQ(parse_config("swarm: {agents: 3}\n", "mem.yaml").dds.security, S::kUnset);
  EXPECT_EQ(parse_config("swarm: {agents: 3}\n", "mem.yaml").dds.security_dir, "");
  EXPECT_EQ(parse_config("dds: {security: 'off'}\n", "mem.yaml").dds.security, S::kOff);
  EXPECT_EQ(parse_config("dds: {security: off}\n", "mem.yaml").dds.security_dir, "");
  const auto on = parse_config("dds: {security: /etc/fdpe/security}\n", "mem.yaml").dds;
  EXPECT_EQ(on.security, S::kOn);
  EXPECT_EQ(on.security_dir, "/etc/fdpe/security");
  EXPECT_EQ(parse_error("dds:\n  security: \"\"\n"),
            "mem.yaml:2: dds.security is empty: give the folder written by `fdpe-swarm certs CONFIG DIR`, or off to run "
            "without DDS-Security (docs/security.md) (got \"\")");
  // The participants of one host that secure (unicast) discovery must reach: agents + spares.
  EXPECT_EQ(parse_config("swarm: {agents: 3}\n", "mem.yaml").dds.local_participants, 3 + fdpe::config::kSpareParticipants);
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("fdpe-config-sec-" + std::to_string(::getpid()))).string();
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/a.yaml") << "dds:\n  security: certs/./swarm\n";
  EXPECT_EQ(load_config(dir + "/a.yaml").dds.security_dir, (std::filesystem::path(dir) / "certs/swarm").string());
  std::filesystem::remove_all(dir);
  EXPECT_EQ(parse_error("dds:\n  discovery_servers: [\"127.0.0.1\"]\n  security: certs\n"),
            "mem.yaml:3: dds.security cannot be combined with dds.discovery_servers in this release (the servers have "
            "no DDS-Security identity; list the hosts in dds.peers instead; docs/security.md) (got 'certs')");
}

TEST(ConfigDds, PeersAreIpv4AddressesAndNotServers) {
  EXPECT_EQ(parse_config("dds: {peers: [10.0.0.1, 10.0.0.2]}\n", "mem.yaml").dds.peers,
            (std::vector<std::string>{"10.0.0.1", "10.0.0.2"}));
  EXPECT_EQ(parse_error("dds:\n  peers: [10.0.0.1, robot-3]\n"),
            "mem.yaml:2: dds.peers[1] must be an IPv4 address (every participant id of the host is tried) (got 'robot-3')");
  EXPECT_NE(parse_error("dds:\n  peers: [10.0.0.1:7400]\n").find("must be an IPv4 address"), std::string::npos);
  EXPECT_NE(parse_error("dds:\n  discovery_servers: [\"10.0.0.9\"]\n  peers: [10.0.0.1]\n").find("two discovery modes"),
            std::string::npos);
  auto cfg = parse_config("swarm: {agents: 3}\n", "mem.yaml");
  fdpe::config::override_peers(cfg, {"10.77.0.1", "10.77.0.254"});
  EXPECT_EQ(cfg.dds.peers.size(), 2u);
  EXPECT_THROW(fdpe::config::override_peers(cfg, {"10.77.0.1:9"}), fdpe::config::ConfigError);
}

// fuzz_config found it (tests/fuzz): an explicit topology for 1.7e9 agents allocated 13 GB for
// its connectivity check before the size limit refused the swarm.
TEST(ConfigLimits, AnExplicitTopologyForTooManyAgentsIsRefusedWithoutAllocatingForThem) {
  const std::string e = parse_error(
      "swarm:\n  agents: 1700056331\ntopology:\n  kind: explicit\n  edges:\n    - [0, 1]\n    - [1, 2]\n");
  EXPECT_NE(e.find("mem.yaml:2: swarm.agents must be at most 1024"), std::string::npos) << e;
}

TEST(ConfigAutoSteps, AutoParsesForFastDiffusionAndChangesTheCanonicalText) {
  const std::string base = "algorithm:\n  runs:\n    - {algorithm: fast_diffusion, mu_theta: ";
  const Config a = parse_config(base + "auto, mu_omega: auto}\n", "m");
  ASSERT_EQ(a.algorithm.runs.size(), 1u);
  EXPECT_TRUE(a.algorithm.runs[0].auto_steps);
  EXPECT_EQ(a.algorithm.runs[0].steps.mu_theta, 0.0);
  const Config n = parse_config(base + "1e-7, mu_omega: 1e-7}\n", "m");
  EXPECT_FALSE(n.algorithm.runs[0].auto_steps);
  EXPECT_NE(canonical_text(a).find("mu_theta=auto"), std::string::npos) << canonical_text(a);
  EXPECT_NE(canonical_text(a), canonical_text(n));
  EXPECT_EQ(parse_config(base + "auto, mu_omega: auto, decay: 0}\n", "m").algorithm.runs[0].steps.decay, 0.0);
}

TEST(ConfigAutoSteps, BadAutoIsRefusedNamingTheField) {
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: fast_diffusion, mu_theta: auto, mu_omega: 1e-7}\n"),
            "mem.yaml:3: algorithm.runs[0].mu_omega must be auto too: mu_theta and mu_omega are auto together "
            "(mu_theta is auto) (got '1e-7')");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: gtd2, mu_theta: auto, mu_omega: auto}\n"),
            "mem.yaml:3: algorithm.runs[0].mu_theta auto is for fast_diffusion only (the baselines keep their "
            "decaying schedules) (got auto)");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: fast_diffusion, mu_theta: auto, mu_omega: auto, "
                        "decay: 0.1}\n"),
            "mem.yaml:3: algorithm.runs[0].decay must be 0 with auto steps (they are constant) (got '0.1')");
  EXPECT_EQ(parse_error("algorithm:\n  runs:\n    - {algorithm: fast_diffusion, mu_theta: automatic, mu_omega: 1}\n"),
            "mem.yaml:3: algorithm.runs[0].mu_theta must be a number (got 'automatic')");
}

}  // namespace
}  // namespace fdpe::config
