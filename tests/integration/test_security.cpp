// DDS-Security end to end (docs/security.md): real fdpe-swarm, fdpe-agent and fdpe-datagen
// processes with the certificates `fdpe-swarm certs` writes, and fdpe-test-foreign as the
// outsider (no credentials, or credentials of another CA) and as a compromised agent (agent 3's
// own credentials).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "fdpe/problem/scenario.hpp"
#include "../support/process.hpp"
#include "../support/small_swarm.hpp"

namespace fs = std::filesystem;
namespace test = fdpe::test;

namespace {

using Swarm = test::SmallSwarm;

int count_of(const std::string& text, const std::string& needle) {
  int n = 0;
  for (auto p = text.find(needle); p != std::string::npos; p = text.find(needle, p + 1)) ++n;
  return n;
}

std::string slurp(const fs::path& p) { return test::Process::slurp(p.string()); }

/// small.yaml with K agents, E epochs and dds.security: <dir>/certs (the certificates are not
/// there yet: certs() writes them). The services' start-up waits (default 120 s) are scaled like
/// the test's own: under TSan, ten secure agents on two cores took longer than 120 s to get
/// their data (two agents exited 3, 2026-12-15).
Swarm make_swarm(const std::string& name, int K, int epochs, int salt) {
  const fs::path certs = fs::temp_directory_path() / ("fdpe-sec-" + name + "-" + std::to_string(getpid())) / "certs";
  const std::string wait = std::to_string(test::scaled(120));
  return test::make_small_swarm("fdpe-sec", name, K, epochs, salt,
                                {true, "  security: " + certs.string() + "\n  start_timeout_s: " + wait +
                                           "\n  datagen_linger_s: " + wait + "\n"});
}

/// Runs `fdpe-swarm certs` for s into `dir` with `extra` options; returns its exit code.
int certs(const Swarm& s, const fs::path& dir, const std::vector<std::string>& extra = {}, std::string* err = nullptr) {
  std::vector<std::string> argv = {FDPE_SWARM_BIN, "certs", s.yaml.string(), dir.string()};
  argv.insert(argv.end(), extra.begin(), extra.end());
  test::Process p(argv, s.log("certs.out").string(), s.log("certs.err").string());
  const int rc = p.wait(120);
  if (err) *err = p.err();
  return rc;
}

fs::path certs_dir(const Swarm& s) { return s.cfg.dds.security_dir; }

std::vector<std::string> foreign(const Swarm& s, std::vector<std::string> extra) {
  std::vector<std::string> argv = {FDPE_FOREIGN_BIN, "--domain", std::to_string(s.cfg.dds.domain), "--profiles",
                                   s.cfg.dds.profiles_file, "--run-id", s.cfg.swarm.run_id, "--liveliness-lease",
                                   std::to_string(s.cfg.dds.liveliness_lease_s)};
  argv.insert(argv.end(), extra.begin(), extra.end());
  return argv;
}

/// The incarnation in agent k's (last) agent_start line, 0 if none yet.
std::uint64_t incarnation_of(const Swarm& s, int k) {
  const std::string log = slurp(s.results() / "logs" / ("agent-" + std::to_string(k) + ".log"));
  const std::regex re("\"event\":\"agent_start\",\"incarnation\":([0-9]+)");
  std::uint64_t v = 0;
  for (auto it = std::sregex_iterator(log.begin(), log.end(), re); it != std::sregex_iterator(); ++it)
    v = std::stoull((*it)[1]);
  return v;
}

bool has_epoch(const Swarm& s, int k) {
  return slurp(s.results() / "logs" / ("agent-" + std::to_string(k) + ".log")).find("\"event\":\"epoch\"") != std::string::npos;
}

/// Stops a launcher still running when the test leaves early (a failed ASSERT): SIGTERM lets it
/// stop its agents and datagen, where the Process destructor's SIGKILL would orphan them.
struct StopSwarm {
  test::Process& p;
  ~StopSwarm() {
    if (p.running()) {
      p.signal(SIGTERM);
      p.wait(60);
    }
  }
};

void done(const Swarm& s) {
  if (!::testing::Test::HasFailure()) {
    fs::remove_all(s.dir);
    fs::remove_all(certs_dir(s).parent_path());
  }
}

}  // namespace

// The folder `fdpe-swarm certs` writes: keys 0600 (CA keys in a 0700 folder), a permissions
// document per participant with only its own partitions, and CAs reused when issuing again.
TEST(Security, CertsWritesPrivateKeysOnlyTheOwnerReadsAndPermissionsFromTheTopology) {
  const Swarm s = make_swarm("layout", 5, 3, 40);
  const fs::path d = certs_dir(s);
  ASSERT_EQ(certs(s, d), 0);
  auto mode = [](const fs::path& p) {
    struct stat st {};
    EXPECT_EQ(::stat(p.c_str(), &st), 0) << p;
    return st.st_mode & 07777;
  };
  // The CA keys live in the offline folder beside it, never in what is deployed.
  const fs::path offline = d.parent_path() / (d.filename().string() + "-ca");
  EXPECT_EQ(mode(offline), 0700u);
  EXPECT_EQ(mode(offline / "identity_ca.key.pem"), 0600u);
  EXPECT_EQ(mode(offline / "permissions_ca.key.pem"), 0600u);
  EXPECT_EQ(mode(offline / "issued.tsv"), 0600u);
  for (const auto& e : fs::recursive_directory_iterator(d))
    if (e.path().filename() == "key.pem")
      EXPECT_EQ(e.path().parent_path().parent_path(), d) << e.path();
    else
      EXPECT_EQ(e.path().string().find(".key.pem"), std::string::npos) << e.path();
  for (const std::string id : {"agent-0", "agent-4", "datagen", "monitor"}) {
    EXPECT_EQ(mode(d / id / "key.pem"), 0600u) << id;
    EXPECT_TRUE(fs::exists(d / id / "cert.pem")) << id;
    EXPECT_TRUE(fs::exists(d / id / "permissions.p7s")) << id;
  }
  const auto net = fdpe::problem::build_network(s.cfg);
  const std::string p2 = slurp(d / "agent-2" / "permissions.xml");
  EXPECT_NE(p2.find("<subject_name>CN=agent-2,O=FDPE</subject_name>"), std::string::npos) << p2;
  // Publishes in agent.2 only; subscribes exactly to its neighbours' partitions.
  EXPECT_EQ(count_of(p2, "<partition>agent.2</partition>"), 1) << p2;
  for (int k = 0; k < 5; ++k) {
    if (k == 2) continue;
    const bool neighbour = std::count(net.graph.neighbours[2].begin(), net.graph.neighbours[2].end(), k) > 0;
    EXPECT_EQ(count_of(p2, "<partition>agent." + std::to_string(k) + "</partition>"), neighbour ? 1 : 0) << k << p2;
  }
  EXPECT_EQ(slurp(d / "monitor" / "permissions.xml").find("<publish>"), std::string::npos);
  // Issuing one identity again keeps the CAs (the other certificates stay valid).
  const std::string ca = slurp(d / "identity_ca.pem");
  const std::string old3 = slurp(d / "agent-3" / "cert.pem");
  ASSERT_EQ(certs(s, d, {"--only", "agent-3"}), 0);
  EXPECT_EQ(slurp(d / "identity_ca.pem"), ca);
  EXPECT_NE(slurp(d / "agent-3" / "cert.pem"), old3);
  std::string err;
  EXPECT_EQ(certs(s, d, {"--only", "agent-9"}, &err), 2);
  EXPECT_NE(err.find("no identity 'agent-9'"), std::string::npos) << err;
  done(s);
}

// A secure 10-agent swarm ends with the simulator's bits while two outsiders try their luck all
// along: one without credentials, one with credentials from another CA (its own identity and
// permissions CAs, a perfectly valid agent-5 of the wrong swarm). Neither reads a sample nor
// matches an endpoint, and the forgeries of the first never reach an agent.
TEST(Security, ASecureSwarmMatchesTheSimulatorAndOutsidersNeitherReadNorWrite) {
  const Swarm s = make_swarm("swarm", 10, 40, 41);
  ASSERT_EQ(certs(s, certs_dir(s)), 0);
  const fs::path other = certs_dir(s).parent_path() / "other-ca";
  ASSERT_EQ(certs(s, other), 0);
  const std::string kMadeUp = "4242424242";
  test::Process plain(foreign(s, {"--mode", "reader", "--ignore-incarnation", kMadeUp}), s.log("plain.out").string(),
                      s.log("plain.err").string());
  // agent-5 of the other CA may read its neighbours' partitions (its own permissions allow it).
  const auto net = fdpe::problem::build_network(s.cfg);
  const std::string from = "agent." + std::to_string(net.graph.neighbours[5].at(0));
  test::Process alien(foreign(s, {"--mode", "reader", "--security", other.string(), "--identity", "agent-5",
                                  "--read-partition", from}),
                      s.log("alien.out").string(), s.log("alien.err").string());
  ASSERT_TRUE(test::wait_until([&] { return plain.out().find("ready") != std::string::npos; }, 60)) << plain.err();
  ASSERT_TRUE(test::wait_until([&] { return alien.out().find("ready") != std::string::npos; }, 60)) << alien.err();
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, s.log("swarm.out").string(),
                      s.log("swarm.err").string());
  const StopSwarm stop_swarm{swarm};
  // A launcher that ends early (an agent or the generator failed) ends the wait too.
  test::wait_until([&] { return has_epoch(s, 3) || !swarm.running(); }, 300);
  ASSERT_TRUE(has_epoch(s, 3)) << swarm.out() << swarm.err();
  // Without credentials, forged vectors into agent 3's partition. It cannot read agent 3's
  // incarnation, so it makes one up; had they been delivered, the agents would have logged
  // unknown_incarnation rejections. The plain reader ignores them (it matches the forger).
  test::Process forge(foreign(s, {"--mode", "flood", "--as-agent", "3", "--incarnation", kMadeUp, "--count", "5000",
                                  "--from-epoch", "1", "--to-epoch", "3"}),
                      s.log("forge.out").string(), s.log("forge.err").string());
  EXPECT_EQ(forge.wait(300), 0) << forge.err();
  ASSERT_EQ(swarm.wait(900), 0) << swarm.out() << swarm.err();
  test::expect_bit_identical_to_simulator(s);
  for (auto* p : {&plain, &alien}) {
    p->signal(SIGTERM);
    EXPECT_EQ(p->wait(60), 0) << p->err();
    EXPECT_NE(p->out().find("\"taken\":0,"), std::string::npos) << p->out();
  }
  for (int k = 0; k < 10; ++k) {
    const std::string log = slurp(s.results() / "logs" / ("agent-" + std::to_string(k) + ".log"));
    EXPECT_EQ(log.find("sample_rejected"), std::string::npos) << "agent " << k << " saw a forgery: " << log;
    EXPECT_NE(log.find("\"subject\":\"CN=agent-" + std::to_string(k) + ",O=FDPE\""), std::string::npos) << log;
  }
  done(s);
}

// Agent 3's own credentials, as a compromised agent would use them. The permissions refuse a
// writer in any partition but agent.3. Inside agent.3 it can write, and every kind of forgery
// is refused by the receivers with a log line: vectors claiming agent 5, a status claiming
// agent 5, vectors of the wrong length, NaN vectors, and a flood of rounds far beyond the
// window. The swarm still ends with the simulator's bits.
TEST(Security, ACompromisedAgentIsConfinedToItsPartitionAndItsForgeriesAreRefused) {
  const Swarm s = make_swarm("compromised", 10, 120, 42);
  ASSERT_EQ(certs(s, certs_dir(s)), 0);
  const std::vector<std::string> as3 = {"--security", certs_dir(s).string(), "--identity", "agent-3"};
  auto with = [&](std::vector<std::string> extra) {
    extra.insert(extra.end(), as3.begin(), as3.end());
    return foreign(s, extra);
  };
  {  // Denied before anything is sent: agent 3's writer in agent.5, for vectors and for statuses.
    test::Process p(with({"--mode", "flood", "--as-agent", "5", "--incarnation", "1", "--count", "1"}),
                    s.log("deny1.out").string(), s.log("deny1.err").string());
    EXPECT_EQ(p.wait(120), 4) << p.out() << p.err();
    EXPECT_NE(p.out().find("\"denied\":\"combine writer\",\"partition\":\"agent.5\""), std::string::npos) << p.out();
    test::Process q(with({"--mode", "status", "--as-agent", "5"}), s.log("deny2.out").string(), s.log("deny2.err").string());
    EXPECT_EQ(q.wait(120), 4) << q.out() << q.err();
  }
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, s.log("swarm.out").string(),
                      s.log("swarm.err").string());
  const StopSwarm stop_swarm{swarm};
  test::wait_until([&] { return has_epoch(s, 3) || !swarm.running(); }, 300);
  ASSERT_TRUE(has_epoch(s, 3)) << swarm.out() << swarm.err();
  const std::string inc = std::to_string(incarnation_of(s, 3));
  std::vector<std::unique_ptr<test::Process>> attacks;
  auto attack = [&](const std::string& name, std::vector<std::string> extra) {
    attacks.push_back(std::make_unique<test::Process>(with(extra), s.log(name + ".out").string(), s.log(name + ".err").string()));
  };
  attack("claim5", {"--mode", "flood", "--as-agent", "5", "--writer-agent", "3", "--incarnation", inc, "--count", "300",
                    "--from-epoch", "1", "--to-epoch", "2"});
  attack("short", {"--mode", "flood", "--as-agent", "3", "--incarnation", inc, "--count", "300", "--phi", "short",
                   "--from-epoch", "1", "--to-epoch", "2"});
  attack("nan", {"--mode", "flood", "--as-agent", "3", "--incarnation", inc, "--count", "300", "--phi", "nan",
                 "--from-epoch", "1", "--to-epoch", "2"});
  attack("future", {"--mode", "flood", "--as-agent", "3", "--incarnation", inc, "--count", "20000", "--from-epoch", "100",
                    "--to-epoch", "119"});  // rounds of this run, far beyond the window
  test::Process status(with({"--mode", "status", "--as-agent", "5", "--writer-agent", "3"}), s.log("status.out").string(),
                       s.log("status.err").string());
  for (std::size_t i = 0; i < attacks.size(); ++i) EXPECT_EQ(attacks[i]->wait(300), 0) << i << attacks[i]->err();
  // The forged status has reached the launcher's reader before the swarm may end.
  EXPECT_TRUE(test::wait_until([&] { return status.out().find("\"matched\":true") != std::string::npos; }, 120))
      << status.out() << status.err();
  ASSERT_EQ(swarm.wait(900), 0) << swarm.out() << swarm.err();
  test::expect_bit_identical_to_simulator(s);
  status.signal(SIGTERM);
  EXPECT_EQ(status.wait(60), 0) << status.err();
  // Every neighbour of agent 3 refused what it got, by reason.
  const auto net = fdpe::problem::build_network(s.cfg);
  std::string logs;
  for (int n : net.graph.neighbours[3]) logs += slurp(s.results() / "logs" / ("agent-" + std::to_string(n) + ".log"));
  EXPECT_NE(logs.find("\"reason\":\"sender_mismatch\""), std::string::npos) << logs.substr(0, 4000);
  EXPECT_TRUE(std::regex_search(logs, std::regex("\"reason\":\"wrong_length\""))) << logs.substr(0, 4000);
  EXPECT_TRUE(std::regex_search(logs, std::regex("\"reason\":\"non_finite\""))) << logs.substr(0, 4000);
  EXPECT_NE(logs.find("\"reason\":\"outside_window\""), std::string::npos);
  // The forged status ("failed", claiming agent 5, from agent 3's writer) was refused by the
  // launcher's status reader (the generator, done by then, no longer listens), and the launcher
  // did not count agent 5 as failed: it exited 0 above.
  const std::string sw = slurp(s.results() / "logs" / "swarm.log");
  EXPECT_TRUE(std::regex_search(sw, std::regex("\"event\":\"sample_rejected\"[^\n]*\"reason\":\"sender_mismatch\"[^\n]*\"topic\":\"fdpe_status\"")))
      << sw.substr(0, 4000);
  done(s);
}

// Refused at start, with one line naming the file: agent 3 whose permissions are signed by
// another CA, and agent 3 whose certificate expired (issued again with a validity in the past).
TEST(Security, PermissionsOfAnotherCaAndAnExpiredCertificateAreRefusedWithTheFileNamed) {
  const Swarm s = make_swarm("refused", 4, 3, 43);
  const fs::path d = certs_dir(s);
  ASSERT_EQ(certs(s, d), 0);
  const fs::path other = d.parent_path() / "other-ca";
  ASSERT_EQ(certs(s, other), 0);
  auto agent3 = [&](const std::string& name) {
    test::Process p({FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "3"}, s.log(name + ".out").string(),
                    s.log(name + ".err").string());
    const int rc = p.wait(120);
    return std::make_pair(rc, p.err() + p.out());
  };
  fs::copy_file(other / "agent-3" / "permissions.p7s", d / "agent-3" / "permissions.p7s",
                fs::copy_options::overwrite_existing);
  auto [rc1, out1] = agent3("wrong-ca");
  EXPECT_EQ(rc1, 2) << out1;
  EXPECT_NE(out1.find((d / "agent-3" / "permissions.p7s").string() + ": its signature does not verify against the permissions CA"),
            std::string::npos)
      << out1;
  ASSERT_EQ(certs(s, d, {"--only", "agent-3", "--not-before", "2020-01-01T00:00:00Z", "--days", "1"}), 0);
  auto [rc2, out2] = agent3("expired");
  EXPECT_EQ(rc2, 2) << out2;
  EXPECT_NE(out2.find((d / "agent-3" / "cert.pem").string() + ": certificate expired on 2020-01-02T00:00:00Z"),
            std::string::npos)
      << out2;
  done(s);
}

// Revocation (docs/security.md, "Revoking a robot"): agent 3's robot is lost. The offline CA
// revokes it; its neighbours restart on the new CRL. Agent 3 restarted from a folder holding the
// CRL refuses itself with one line; from a stale folder (a robot the CRL never reached) it is
// refused by its neighbours' handshakes, which say why, and they report it lost and end with
// exit 3 (the graph is fixed). A CRL past its nextUpdate, or a governance of another domain, is
// refused before DDS with the file named.
TEST(Security, ARevokedAgentIsRefusedAndItsNeighboursReportItLost) {
  const Swarm s = test::make_small_swarm(
      "fdpe-sec", "revoke", 4, 100000, 44,
      {true, "  security: " + (fs::temp_directory_path() / ("fdpe-sec-revoke-" + std::to_string(getpid())) / "certs").string() +
                 "\n  start_timeout_s: " + std::to_string(test::scaled(60)) + "\n  rejoin_timeout_s: 10\n"
                 "  liveliness_lease_s: 2\n  log_interval_s: 1\n"});
  const fs::path d = certs_dir(s);
  ASSERT_EQ(certs(s, d), 0);
  const fs::path stale = d.parent_path() / "stale";
  fs::copy(d, stale, fs::copy_options::recursive);
  const fs::path stale_yaml = s.dir / "stale.yaml";
  {
    std::string text = slurp(s.yaml);
    const auto at = text.find("  security: " + d.string());
    ASSERT_NE(at, std::string::npos);
    text.replace(at, ("  security: " + d.string()).size(), "  security: " + stale.string());
    std::ofstream(stale_yaml) << text;
  }
  const auto net = fdpe::problem::build_network(s.cfg);
  const std::vector<int> nb = net.graph.neighbours[3];
  ASSERT_FALSE(nb.empty());
  std::map<std::string, int> starts;
  auto start = [&](const std::string& name, std::vector<std::string> argv) {
    const int n = ++starts[name];
    return std::make_unique<test::Process>(argv, s.log(name + "." + std::to_string(n) + ".out").string(),
                                           s.log(name + "." + std::to_string(n) + ".err").string());
  };
  auto agent = [&](int k, const fs::path& yaml) {
    return start("agent-" + std::to_string(k), {FDPE_AGENT_BIN, "--config", yaml.string(), "--id", std::to_string(k)});
  };
  std::map<int, std::unique_ptr<test::Process>> a;
  auto datagen = start("datagen", {FDPE_DATAGEN_BIN, "--config", s.yaml.string()});
  for (int k = 0; k < 4; ++k) a[k] = agent(k, s.yaml);
  struct Stop {
    std::map<int, std::unique_ptr<test::Process>>& a;
    std::unique_ptr<test::Process>& datagen;
    ~Stop() {
      for (auto& [k, p] : a)
        if (p && p->running()) p->signal(SIGKILL);
      if (datagen && datagen->running()) datagen->signal(SIGKILL);
    }
  } stop{a, datagen};
  ASSERT_TRUE(test::wait_until([&] { return slurp(s.log("agent-3.1.err")).find("\"event\":\"epoch\"") != std::string::npos; }, 120))
      << slurp(s.log("agent-3.1.err"));
  std::string err;
  ASSERT_EQ(certs(s, d, {"--revoke", "agent-3", "--crl-days", "2"}, &err), 0) << err;
  ASSERT_TRUE(fs::exists(d / "identity_crl.pem"));
  a[3]->signal(SIGKILL);
  a[3]->wait(30);
  for (int k : nb) {
    a[k]->signal(SIGTERM);
    EXPECT_EQ(a[k]->wait(60), 5);
    a[k] = agent(k, s.yaml);
  }
  // From the folder that holds the CRL, agent 3 refuses itself before DDS.
  auto self = agent(3, s.yaml);
  EXPECT_EQ(self->wait(60), 2);
  EXPECT_NE(self->err().find((d / "agent-3" / "cert.pem").string() + ": certificate revoked on "), std::string::npos)
      << self->err();
  // From the stale folder it starts, and its neighbours refuse it.
  a[3] = agent(3, stale_yaml);
  for (int k : nb) {
    const std::string log = "agent-" + std::to_string(k) + ".2.err";
    EXPECT_EQ(a[k]->wait(120), 3) << slurp(s.log(log)).substr(0, 4000);
    const std::string text = slurp(s.log(log));
    EXPECT_NE(text.find("certificate revoked"), std::string::npos) << "neighbour " << k << " did not say why";
    EXPECT_NE(text.find("\"event\":\"participant_refused\""), std::string::npos) << "neighbour " << k;
    EXPECT_NE(text.find("\"crl_next_update\""), std::string::npos) << "neighbour " << k << " did not load the CRL";
  }
  EXPECT_EQ(slurp(s.log("agent-3.2.err")).find("\"event\":\"epoch\""), std::string::npos);
  for (auto& [k, p] : a)
    if (p->running()) p->signal(SIGTERM);
  for (auto& [k, p] : a) p->wait(60);
  if (datagen->running()) datagen->signal(SIGTERM);
  datagen->wait(60);

  // A CRL past its nextUpdate would break every handshake: refused with the file named. So is a
  // governance written for another DDS domain.
  ASSERT_EQ(certs(s, d, {"--renew-crl", "--crl-days", "1"}), 0);
  const fs::path old_crl = s.dir / "crl-copy.pem";
  fs::copy_file(d / "identity_crl.pem", old_crl);
  auto expect_refused = [&](const std::string& name, const std::string& needle) {
    test::Process p({FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "1"}, s.log(name + ".out").string(),
                    s.log(name + ".err").string());
    EXPECT_EQ(p.wait(60), 2) << name;
    EXPECT_NE(p.err().find(needle), std::string::npos) << name << ": " << p.err();
  };
  {
    // An expired CRL is made by the CA as of a date in the past: --not-before does not apply to
    // CRLs, so the test signs one with openssl from the offline CA (as an operator might).
    const fs::path offline = d.parent_path() / "certs-ca";
    const std::string cnf = (s.dir / "ca.cnf").string();
    std::ofstream(cnf) << "[ca]\ndefault_ca=x\n[x]\ndatabase=" << (s.dir / "index.txt").string()
                       << "\ndefault_md=sha256\ncrlnumber=" << (s.dir / "crlnumber").string() << "\n";
    std::ofstream(s.dir / "index.txt") << "";
    std::ofstream(s.dir / "crlnumber") << "01\n";
    const std::string cmd = "openssl ca -config " + cnf + " -gencrl -crl_lastupdate 20200101000000Z -crl_nextupdate "
                            "20200102000000Z -keyfile " + (offline / "identity_ca.key.pem").string() + " -cert " +
                            (d / "identity_ca.pem").string() + " -out " + (d / "identity_crl.pem").string() +
                            " > " + s.log("openssl").string() + " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << slurp(s.log("openssl"));
  }
  expect_refused("expired-crl", (d / "identity_crl.pem").string() + ": CRL expired on 2020-01-02T00:00:00Z");
  fs::copy_file(old_crl, d / "identity_crl.pem", fs::copy_options::overwrite_existing);
  {
    std::string text = slurp(s.yaml);
    const std::regex dom("\n  domain: [0-9]+");
    std::ofstream(s.yaml) << std::regex_replace(text, dom, "\n  domain: 231", std::regex_constants::format_first_only);
  }
  expect_refused("other-domain", (d / "governance.p7s").string() + ": has no rule for DDS domain 231");
  done(s);
}

// A private key may carry a passphrase (PKI-DH `password`). The participant reads it from
// $CREDENTIALS_DIRECTORY/fdpe-key-passphrase, which systemd's LoadCredential= fills, or from
// $FDPE_KEY_PASSPHRASE_FILE. Without it, or with a wrong one, it refuses with one line; with it,
// a whole swarm (agents, generator, the launcher's monitor) authenticates and ends bit-identical.
TEST(Security, AnEncryptedKeyNeedsItsPassphraseFromACredentialOrAFile) {
  const Swarm s = make_swarm("passphrase", 4, 3, 45);
  const fs::path d = certs_dir(s);
  const fs::path pass = s.dir / "passphrase";
  std::ofstream(pass) << "correct horse battery staple\n";
  ASSERT_EQ(certs(s, d, {"--passphrase-file", pass.string()}), 0);
  EXPECT_NE(slurp(d / "agent-1" / "key.pem").find("-----BEGIN ENCRYPTED PRIVATE KEY-----"), std::string::npos);
  auto agent1 = [&](const std::string& name, const std::vector<std::string>& env) {
    test::Process p({FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "1"}, s.log(name + ".out").string(),
                    s.log(name + ".err").string(), env);
    const int rc = p.wait(120);
    return std::make_pair(rc, p.err());
  };
  const auto [rc1, err1] = agent1("no-passphrase", {});
  EXPECT_EQ(rc1, 2) << err1;
  EXPECT_NE(err1.find((d / "agent-1" / "key.pem").string() + ": the key is encrypted and no passphrase was given"),
            std::string::npos)
      << err1;
  const fs::path creds = s.dir / "credentials";
  fs::create_directories(creds);
  std::ofstream(creds / "fdpe-key-passphrase") << "wrong horse\n";
  const auto [rc2, err2] = agent1("wrong-passphrase", {"CREDENTIALS_DIRECTORY=" + creds.string()});
  EXPECT_EQ(rc2, 2) << err2;
  EXPECT_NE(err2.find("cannot decrypt the key with the passphrase of " + (creds / "fdpe-key-passphrase").string()),
            std::string::npos)
      << err2;
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, s.log("swarm.out").string(),
                      s.log("swarm.err").string(), {"FDPE_KEY_PASSPHRASE_FILE=" + pass.string()});
  const StopSwarm stop_swarm{swarm};
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
  test::expect_bit_identical_to_simulator(s);
  done(s);
}

// Under DDS-Security, Fast DDS 2.9.1 refuses the QoS update that re-announces an endpoint whose
// discovery stalled, so an agent whose handshake (or, in lockstep, a neighbour's vectors) is
// still missing after 5 s creates its readers anew: new endpoints that every neighbour's writer
// discovers afresh. Here three lockstep agents wait for a late fourth long enough to do so
// (each waits on it); their new readers still match it, and the bits are the simulator's.
TEST(Security, AgentsWaitingForALateNeighbourCreateTheirReadersAnewAndStillMatchIt) {
  const fs::path dir = fs::temp_directory_path() / ("fdpe-sec-late-" + std::to_string(getpid())) / "certs";
  const Swarm s = test::make_small_swarm(
      "fdpe-sec", "late", 4, 3, 46,
      {true, "  security: " + dir.string() + "\n  combine_protocol: lockstep\n  start_timeout_s: " +
                 std::to_string(test::scaled(120)) + "\n"});
  ASSERT_EQ(certs(s, certs_dir(s)), 0);
  auto agent = [&](int k) {
    return std::make_unique<test::Process>(
        std::vector<std::string>{FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", std::to_string(k)},
        s.log("agent-" + std::to_string(k) + ".out").string(), s.log("agent-" + std::to_string(k) + ".err").string());
  };
  test::Process datagen({FDPE_DATAGEN_BIN, "--config", s.yaml.string()}, s.log("datagen.out").string(),
                        s.log("datagen.err").string());
  std::vector<std::unique_ptr<test::Process>> agents;
  for (int k = 0; k < 3; ++k) agents.push_back(agent(k));
  const auto net = fdpe::problem::build_network(s.cfg);
  // A line of agent k's log that says it created its readers anew while waiting for its handshake.
  auto recreated = [&](int k) {
    std::istringstream in(slurp(s.log("agent-" + std::to_string(k) + ".err")));
    for (std::string line; std::getline(in, line);)
      if (line.find("\"event\":\"endpoints_reannounced\"") != std::string::npos &&
          line.find("\"for\":\"neighbour_handshake\"") != std::string::npos &&
          line.find("\"how\":\"readers_recreated\"") != std::string::npos)
        return true;
    return false;
  };
  // Every neighbour of agent 3 waits for it, so each of them creates its readers anew.
  for (int k : net.graph.neighbours[3])
    ASSERT_TRUE(test::wait_until([&] { return recreated(k); }, test::scaled(120)))
        << slurp(s.log("agent-" + std::to_string(k) + ".err")).substr(0, 4000);
  agents.push_back(agent(3));
  for (int k = 0; k < 4; ++k) EXPECT_EQ(agents[static_cast<std::size_t>(k)]->wait(300), 0) << agents[static_cast<std::size_t>(k)]->err();
  EXPECT_EQ(datagen.wait(120), 0) << datagen.err();
  for (int k : net.graph.neighbours[3]) {
    const std::string log = slurp(s.log("agent-" + std::to_string(k) + ".err"));
    EXPECT_EQ(log.find("\"ok\":false"), std::string::npos) << "agent " << k << ": " << log.substr(0, 4000);
    EXPECT_EQ(log.find("incompatible update"), std::string::npos) << "agent " << k;
  }
  test::expect_bit_identical_to_simulator(s);
  done(s);
}
