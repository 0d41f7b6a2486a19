// fdpe_deploy: the timeouts relation on the shipped units and every preset, the systemd target
// and drop-ins, and the compose file, generated from a swarm's config.
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "fdpe/config/config.hpp"
#include "fdpe/deploy/deploy.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

const fs::path kSource = FDPE_SOURCE_DIR;

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// `Key=value` of a unit file (the last assignment wins, as in systemd); -1 when absent.
long unit_seconds(const std::string& text, const std::string& key) {
  long v = -1;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key + "=", 0) == 0) v = std::stol(line.substr(key.size() + 1));
  return v;
}

deploy::UnitTimeouts shipped(const std::string& unit) {
  const std::string t = slurp(kSource / "services/systemd" / (unit + ".in"));
  return {unit_seconds(t, "TimeoutStartSec"), unit_seconds(t, "WatchdogSec"), unit_seconds(t, "TimeoutStopSec"),
          unit_seconds(t, "TimeoutAbortSec"), unit_seconds(t, "StartLimitIntervalSec")};
}

std::vector<fs::path> presets() {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(kSource / "config"))
    if (e.path().extension() == ".yaml") out.push_back(e.path());
  out.push_back(kSource / "docker/swarm-5.yaml");
  return out;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}

}  // namespace

TEST(DeployTimeouts, TheShippedAgentUnitFitsEveryPreset) {
  const auto t = shipped("fdpe-agent@.service");
  ASSERT_GT(t.start_s, 0);
  ASSERT_GT(t.watchdog_s, 0);
  ASSERT_GT(t.stop_s, 0);
  ASSERT_GE(presets().size(), 6u);
  for (const auto& p : presets()) {
    const auto cfg = config::load_config(p.string());
    EXPECT_EQ(join(deploy::check_unit_timeouts(t, cfg.dds)), "") << p;
  }
  // The built-in defaults too (a YAML without a dds section).
  EXPECT_EQ(join(deploy::check_unit_timeouts(t, config::DdsConfig{})), "");
}

TEST(DeployTimeouts, TheShippedAgentUnitHasTheBurstAndRestartDelayTheRelationAssumes) {
  const std::string t = slurp(kSource / "services/systemd/fdpe-agent@.service.in");
  EXPECT_EQ(unit_seconds(t, "StartLimitBurst"), deploy::kStartLimitBurst);
  EXPECT_EQ(unit_seconds(t, "RestartSec"), deploy::kRestartSec);
}

TEST(DeployTimeouts, TheShippedDataGeneratorUnitHasTheAgentsWatchdogAndStopTimeout) {
  const auto a = shipped("fdpe-agent@.service"), d = shipped("fdpe-datagen.service");
  EXPECT_EQ(d.watchdog_s, a.watchdog_s);
  EXPECT_EQ(d.stop_s, a.stop_s);
  EXPECT_EQ(d.abort_s, a.abort_s);
  EXPECT_GT(d.start_s, 0);
}

TEST(DeployTimeouts, EachBrokenRelationIsNamedWithBothValues) {
  config::DdsConfig d;  // 120, 30, 60, 30
  EXPECT_TRUE(deploy::check_unit_timeouts({270, 10, 45, 10, 600}, d).empty());
  auto bad = deploy::check_unit_timeouts({269, 10, 45, 10, 600}, d);
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_NE(bad[0].find("TimeoutStartSec=269"), std::string::npos) << bad[0];
  EXPECT_NE(bad[0].find("dds.start_timeout_s (120)"), std::string::npos) << bad[0];
  bad = deploy::check_unit_timeouts({270, 11, 45, 10, 600}, d);
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_NE(bad[0].find("WatchdogSec=11"), std::string::npos) << bad[0];
  EXPECT_EQ(deploy::check_unit_timeouts({270, 1, 45, 1, 600}, d).size(), 1u);
  bad = deploy::check_unit_timeouts({270, 10, 44, 10, 600}, d);
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_NE(bad[0].find("TimeoutStopSec=44"), std::string::npos) << bad[0];
  EXPECT_EQ(deploy::check_unit_timeouts({0, 0, 0, 0, 0}, d).size(), 5u);
  bad = deploy::check_unit_timeouts({270, 10, 45, 10, 610}, d);
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_NE(bad[0].find("StartLimitIntervalSec=610"), std::string::npos) << bad[0];
  d.start_timeout_s = 60;  // five timed-out starts take 5 x 62 = 310 s
  EXPECT_EQ(deploy::unit_timeouts_for(d, "x.yaml").start_limit_interval_s, 309);
  EXPECT_EQ(deploy::check_unit_timeouts({270, 10, 45, 10, 600}, d).size(), 1u);
  d.start_timeout_s = 120;
  bad = deploy::check_unit_timeouts({270, 10, 45, 11, 600}, d);
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_NE(bad[0].find("TimeoutAbortSec=11"), std::string::npos) << bad[0];
}

TEST(DeployTimeouts, TheGeneratedTimeoutsFitTheirConfig) {
  config::DdsConfig d;
  auto t = deploy::unit_timeouts_for(d, "x.yaml");
  EXPECT_EQ(t.start_s, 270);
  EXPECT_EQ(t.watchdog_s, 10);
  EXPECT_EQ(t.stop_s, 45);
  EXPECT_EQ(t.start_limit_interval_s, 600);  // 5 x (120 + 2) = 610
  d.start_timeout_s = 600;  // the K=100 long test
  d.iteration_timeout_s = 7.5;
  d.end_timeout_s = 120.5;
  t = deploy::unit_timeouts_for(d, "x.yaml");
  EXPECT_EQ(t.start_s, 1230);
  EXPECT_EQ(t.watchdog_s, 2);
  EXPECT_EQ(t.stop_s, 136);
  EXPECT_EQ(t.abort_s, 2);
  EXPECT_EQ(t.start_limit_interval_s, 600);  // 5 x (600 + 2) - 1 is above the 600 s cap
  EXPECT_TRUE(deploy::check_unit_timeouts(t, d).empty()) << join(deploy::check_unit_timeouts(t, d));
  d.iteration_timeout_s = 5;
  try {
    deploy::unit_timeouts_for(d, "x.yaml");
    FAIL() << "no watchdog fits a 5 s iteration timeout";
  } catch (const config::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("x.yaml: dds.iteration_timeout_s (5)"), std::string::npos) << e.what();
  }
}

TEST(DeploySystemd, TheTargetWantsTheDataGeneratorAndExactlyTheKAgentsOfTheConfig) {
  for (int K : {1, 10, 23}) {
    auto cfg = config::load_config((kSource / "config/swarm-demo.yaml").string());
    cfg.swarm.agents = K;
    const auto files = deploy::systemd_units(cfg, "/etc/fdpe/swarm.yaml");
    ASSERT_EQ(files.size(), 3u);
    const std::string& target = files.at("fdpe-swarm.target");
    std::set<std::string> wanted;
    std::istringstream in(target);
    for (std::string line; std::getline(in, line);)
      if (line.rfind("Wants=", 0) == 0) {
        std::istringstream w(line.substr(6));
        for (std::string u; w >> u;) wanted.insert(u);
      }
    std::set<std::string> expected = {"fdpe-datagen.service"};
    for (int k = 0; k < K; ++k) expected.insert("fdpe-agent@" + std::to_string(k) + ".service");
    EXPECT_EQ(wanted, expected) << target;
    const std::string& agent = files.at("fdpe-agent@.service.d/50-fdpe-swarm.conf");
    EXPECT_NE(agent.find("Environment=\"FDPE_CONFIG=/etc/fdpe/swarm.yaml\""), std::string::npos) << agent;
    const deploy::UnitTimeouts t{unit_seconds(agent, "TimeoutStartSec"), unit_seconds(agent, "WatchdogSec"),
                                 unit_seconds(agent, "TimeoutStopSec"), unit_seconds(agent, "TimeoutAbortSec"),
                                 unit_seconds(agent, "StartLimitIntervalSec")};
    EXPECT_TRUE(deploy::check_unit_timeouts(t, cfg.dds).empty());
    EXPECT_NE(files.at("fdpe-datagen.service.d/50-fdpe-swarm.conf").find("FDPE_CONFIG=/etc/fdpe/swarm.yaml"),
              std::string::npos);
  }
}

TEST(DeploySystemd, TheConfigPathIsQuotedForSystemdAndMustBeAbsolute) {
  const auto cfg = config::load_config((kSource / "config/swarm-demo.yaml").string());
  const auto files = deploy::systemd_units(cfg, "/srv/my \"swarm\"/s.yaml");
  EXPECT_NE(files.at("fdpe-agent@.service.d/50-fdpe-swarm.conf").find(R"(Environment="FDPE_CONFIG=/srv/my \"swarm\"/s.yaml")"),
            std::string::npos);
  EXPECT_THROW(deploy::systemd_units(cfg, "swarm.yaml"), config::ConfigError);
  // % starts a systemd specifier: doubled.
  EXPECT_NE(deploy::systemd_units(cfg, "/srv/100%i/s.yaml").at("fdpe-agent@.service.d/50-fdpe-swarm.conf")
                .find(R"(Environment="FDPE_CONFIG=/srv/100%%i/s.yaml")"),
            std::string::npos);
}

TEST(DeployCompose, OneServicePerAgentAndTheDataGeneratorWithBoundedRestartsAndAHealthcheck) {
  const auto cfg = config::load_config((kSource / "docker/swarm-5.yaml").string());
  deploy::ComposeOptions o;
  o.config_mount = "./swarm-5.yaml";
  o.max_restarts = 4;
  const YAML::Node doc = YAML::Load(deploy::compose_file(cfg, o));
  const YAML::Node services = doc["services"];
  ASSERT_TRUE(services.IsMap());
  EXPECT_EQ(services.size(), 6u);
  for (int k = 0; k < 5; ++k) {
    const YAML::Node s = services["agent-" + std::to_string(k)];
    ASSERT_TRUE(s) << "agent-" << k;
    // The merge key is resolved by compose; here, the anchor's content is under "<<".
    const YAML::Node base = s["<<"];
    ASSERT_TRUE(base);
    EXPECT_EQ(base["restart"].as<std::string>(), "on-failure:4");
    EXPECT_EQ(base["healthcheck"]["test"][0].as<std::string>(), "CMD-SHELL");
    // $$ is compose's escape for a literal $: the shell sees $(( $(date +%s) - $(stat ...) )).
    EXPECT_EQ(base["healthcheck"]["test"][1].as<std::string>(),
              std::string("test $$(( $$(date +%s) - $$(stat -c %Y ") + deploy::kContainerHealthFile + ") )) -lt 30");
    EXPECT_EQ(base["environment"]["FDPE_HEALTH_FILE"].as<std::string>(), deploy::kContainerHealthFile);
    // A state volume of its own, mounted into this agent alone, and the config.
    EXPECT_EQ(s["volumes"][0].as<std::string>(), "fdpe-agent-" + std::to_string(k) + ":/var/lib/fdpe");
    EXPECT_EQ(s["volumes"][1].as<std::string>(), "./swarm-5.yaml:/etc/fdpe/swarm.yaml:ro");
    EXPECT_TRUE(doc["volumes"]["fdpe-agent-" + std::to_string(k)]);
    std::vector<std::string> cmd;
    for (const auto& c : s["command"]) cmd.push_back(c.as<std::string>());
    ASSERT_GE(cmd.size(), 5u);
    EXPECT_EQ(cmd[0], "fdpe-agent");
    EXPECT_EQ(cmd[4], std::to_string(k));
    EXPECT_NE(std::find(cmd.begin(), cmd.end(), "/var/lib/fdpe/agent-" + std::to_string(k)), cmd.end());
  }
  EXPECT_EQ(services["datagen"]["command"][0].as<std::string>(), "fdpe-datagen");
  EXPECT_EQ(services["datagen"]["command"][3].as<std::string>(), "--serve");
  EXPECT_EQ(doc["networks"]["fdpe"]["driver"].as<std::string>(), "bridge");
}

// Under DDS-Security each unit gets its own key as a credential, from the folder as the units
// see it (a folder relative to the YAML moves with --config-path); without it, no credential.
// Shared memory cannot serve units that each run as a user of their own.
TEST(DeploySystemd, UnderSecurityEachUnitLoadsItsOwnKeyAsACredential) {
  auto cfg = config::load_config((kSource / "config/swarm-demo.yaml").string());
  auto agent_of = [](const std::map<std::string, std::string>& f) { return f.at("fdpe-agent@.service.d/50-fdpe-swarm.conf"); };
  auto datagen_of = [](const std::map<std::string, std::string>& f) { return f.at("fdpe-datagen.service.d/50-fdpe-swarm.conf"); };
  EXPECT_EQ(agent_of(deploy::systemd_units(cfg, "/etc/fdpe/swarm.yaml")).find("LoadCredential"), std::string::npos);
  cfg.dds.security = config::DdsConfig::Security::kOn;
  cfg.dds.security_dir = "/etc/fdpe/security";
  auto files = deploy::systemd_units(cfg, "/etc/fdpe/swarm.yaml");
  EXPECT_NE(agent_of(files).find("\nLoadCredential=fdpe-key:/etc/fdpe/security/agent-%i/key.pem\n"), std::string::npos)
      << agent_of(files);
  EXPECT_NE(datagen_of(files).find("\nLoadCredential=fdpe-key:/etc/fdpe/security/datagen/key.pem\n"), std::string::npos)
      << datagen_of(files);
  cfg.dds.security_dir = (std::filesystem::absolute(cfg.source).parent_path() / "certs").string();
  files = deploy::systemd_units(cfg, "/srv/robot/swarm.yaml");
  EXPECT_NE(agent_of(files).find("LoadCredential=fdpe-key:/srv/robot/certs/agent-%i/key.pem"), std::string::npos)
      << agent_of(files);
  cfg.dds.participant_profile = "fdpe_participant_shm";
  EXPECT_THROW(deploy::systemd_units(cfg, "/etc/fdpe/swarm.yaml"), config::ConfigError);
}

// Under DDS-Security a compose file gives each container only the public files and its own
// identity, its key as a secret, a fixed address and every address as its peers; each service
// has a volume of its own.
TEST(DeployCompose, UnderSecurityEachContainerGetsOnlyItsOwnIdentity) {
  auto cfg = config::load_config((kSource / "docker/swarm-5.yaml").string());
  cfg.dds.security = config::DdsConfig::Security::kOn;
  cfg.dds.security_dir = (kSource / "docker" / "security").string();
  deploy::ComposeOptions o;
  o.config_mount = "./swarm-5.yaml";
  EXPECT_THROW(deploy::compose_file(cfg, o), config::ConfigError);  // nowhere for the keys
  o.security_mount = "./security";
  o.secrets_mount = "./fdpe-secrets";
  const std::string text = deploy::compose_file(cfg, o);
  const YAML::Node doc = YAML::Load(text);
  const YAML::Node a3 = doc["services"]["agent-3"];
  std::string mounts;
  for (const auto& v : a3["volumes"]) mounts += v.as<std::string>() + "\n";
  EXPECT_NE(mounts.find("fdpe-agent-3:/var/lib/fdpe\n"), std::string::npos) << mounts;
  EXPECT_NE(mounts.find("./security/agent-3/cert.pem:/etc/fdpe/security/agent-3/cert.pem:ro\n"), std::string::npos) << mounts;
  EXPECT_NE(mounts.find("./security/governance.p7s:/etc/fdpe/security/governance.p7s:ro\n"), std::string::npos) << mounts;
  EXPECT_EQ(mounts.find("agent-4"), std::string::npos) << mounts;
  EXPECT_EQ(mounts.find("key"), std::string::npos) << mounts;
  EXPECT_EQ(a3["secrets"][0]["source"].as<std::string>(), "agent-3-key");
  EXPECT_EQ(a3["secrets"][0]["target"].as<std::string>(), "fdpe-key");
  EXPECT_EQ(a3["networks"]["fdpe"]["ipv4_address"].as<std::string>(), "10.211.0.13");
  EXPECT_NE(text.find("--peers, \"10.211.0.2,10.211.0.10,10.211.0.11,10.211.0.12,10.211.0.13,10.211.0.14\""), std::string::npos);
  EXPECT_EQ(doc["secrets"]["agent-3-key"]["file"].as<std::string>(), "./fdpe-secrets/agent-3.key.pem");
  EXPECT_EQ(doc["x-fdpe"]["environment"]["CREDENTIALS_DIRECTORY"].as<std::string>(), "/run/secrets");
  EXPECT_FALSE(doc["volumes"]["fdpe-state"]);
  EXPECT_TRUE(doc["volumes"]["fdpe-agent-4"]);
  o.subnet = "10.211.0.0/16";
  EXPECT_THROW(deploy::compose_file(cfg, o), config::ConfigError);
}

TEST(DeployCompose, ALoopbackOrSharedMemoryProfileIsRefusedWithTheFieldNamed) {
  auto cfg = config::load_config((kSource / "config/swarm-demo.yaml").string());
  deploy::ComposeOptions o;
  o.config_mount = "./swarm.yaml";
  for (const std::string p : {"fdpe_participant", "fdpe_participant_shm"}) {
    cfg.dds.participant_profile = p;
    try {
      deploy::compose_file(cfg, o);
      FAIL() << p;
    } catch (const config::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("dds.participant_profile " + p), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("fdpe_participant_lan"), std::string::npos) << e.what();
    }
  }
  cfg.dds.participant_profile = "fdpe_participant_lan";
  // Containers talk over a bridge: no compose file without a security decision.
  try {
    deploy::compose_file(cfg, o);
    FAIL() << "compose without dds.security";
  } catch (const config::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("dds.security is not set"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("fdpe-swarm certs"), std::string::npos) << e.what();
  }
  cfg.dds.security = config::DdsConfig::Security::kOff;
  EXPECT_NO_THROW(deploy::compose_file(cfg, o));
  o.max_restarts = 0;  // Docker's "no limit"
  EXPECT_THROW(deploy::compose_file(cfg, o), config::ConfigError);
}
