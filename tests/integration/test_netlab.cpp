// fdpe_netlab: the namespaces exist while the Lab lives and are gone after it (also after a
// failed construction), hosts reach each other over the bridge, the loss rule drops about the
// share it is given, multicast is dropped when asked, and the labs of dead processes are removed.
// Needs root.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>

#include "../support/process.hpp"
#include "fdpe/netlab/netlab.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

bool have(const std::string& prog) {
  for (const char* d : {"/usr/sbin/", "/usr/bin/", "/sbin/", "/bin/"})
    if (::access((d + prog).c_str(), X_OK) == 0) return true;
  return false;
}

#define REQUIRE_ROOT()                                                                       \
  do {                                                                                       \
    if (::geteuid() != 0 || !have("ip") || !have("nft")) GTEST_SKIP() << "needs root, iproute2, nftables"; \
  } while (0)

bool ns_exists(const std::string& n) { return fs::exists("/run/netns/" + n); }

/// Runs python3 code inside namespace `ns` and returns its stdout.
std::string py_in(const netlab::Lab& lab, const std::string& ns, const std::string& code) {
  const fs::path out = fs::temp_directory_path() / ("fdpe-netlab-test-" + std::to_string(getpid()) + ".out");
  std::vector<std::string> argv = lab.exec_prefix(ns);
  argv.insert(argv.end(), {"/usr/bin/python3", "-c", code});
  runtime::SpawnOptions so;
  so.argv = argv;
  so.search_path = true;
  so.stdout_path = out.string();
  so.stderr_to_stdout = true;
  const int rc = runtime::Subprocess::spawn(so).wait();
  std::string text = test::Process::slurp(out.string());
  fs::remove(out);
  EXPECT_EQ(rc, 0) << text;
  return text;
}

// Host 1 counts the datagrams it receives on port 40001 from 1000 that host 0 sends (unicast, or
// to a multicast group); the receiver stops 1 s after the last one it got.
int received_of_1000(const netlab::Lab& lab, const std::string& to) {
  const std::string recv =
      "import socket,struct,sys\n"
      "s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
      "s.setsockopt(socket.SOL_SOCKET,socket.SO_REUSEADDR,1)\n"
      "s.setsockopt(socket.SOL_SOCKET,33,8<<20)\n"  // SO_RCVBUFFORCE: a burst of 1000 never overflows
      "s.bind(('',40001))\n"
      "s.setsockopt(socket.IPPROTO_IP,socket.IP_ADD_MEMBERSHIP,struct.pack('4s4s',socket.inet_aton('239.255.7.7'),socket.inet_aton('10.77.0.2')))\n"
      "open('/tmp/fdpe-netlab-ready-%d'%" + std::to_string(getpid()) + ",'w').close()\n"
      "s.settimeout(3)\n"
      "n=0\n"
      "try:\n"
      "  while True:\n"
      "    s.recv(100); n+=1; s.settimeout(1)\n"
      "except socket.timeout: pass\n"
      "print(n)\n";
  const std::string ready = "/tmp/fdpe-netlab-ready-" + std::to_string(getpid());
  fs::remove(ready);
  const fs::path out = fs::temp_directory_path() / ("fdpe-netlab-recv-" + std::to_string(getpid()) + ".out");
  std::vector<std::string> argv = lab.exec_prefix(lab.host(1));
  argv.insert(argv.end(), {"/usr/bin/python3", "-c", recv});
  runtime::SpawnOptions so;
  so.argv = argv;
  so.search_path = true;
  so.stdout_path = out.string();
  so.stderr_to_stdout = true;
  auto receiver = runtime::Subprocess::spawn(so);
  EXPECT_TRUE(test::wait_until([&] { return fs::exists(ready); }, 30));
  py_in(lab, lab.host(0),
        "import socket\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
        "s.setsockopt(socket.IPPROTO_IP,socket.IP_MULTICAST_TTL,1)\n"
        "for i in range(1000):\n"
        "  try: s.sendto(b'x'*64,('" + to + "',40001))\n"
        "  except PermissionError: pass\n");  // multicast dropped on output: EPERM
  EXPECT_EQ(receiver.wait(), 0);
  const std::string text = test::Process::slurp(out.string());
  fs::remove(out);
  fs::remove(ready);
  return std::stoi(text);
}

}  // namespace

TEST(Netlab, TheRulesetDropsWhatItIsToldInLinesNftAccepts) {
  const std::string r = netlab::host_ruleset(20, true);
  EXPECT_NE(r.find("iifname \"eth0\" meta l4proto udp numgen random mod 10000 < 2000 counter drop\n"), std::string::npos) << r;
  EXPECT_NE(r.find("iifname \"eth0\" ip daddr 224.0.0.0/4 counter drop\n"), std::string::npos) << r;
  EXPECT_NE(r.find("oifname \"eth0\" ip daddr 224.0.0.0/4 counter drop\n"), std::string::npos) << r;
  const std::string none = netlab::host_ruleset(0, false);
  EXPECT_EQ(none.find("drop\n"), std::string::npos) << none;
  EXPECT_NE(netlab::host_ruleset(2.5, false).find("< 250 counter"), std::string::npos);
  EXPECT_THROW(netlab::host_ruleset(101, false), std::invalid_argument);
}

TEST(Netlab, HostsTalkOverTheBridgeLoseTheirShareAndVanishWithTheLab) {
  REQUIRE_ROOT();
  std::vector<std::string> names;
  {
    netlab::LabOptions o;
    o.hosts = 2;
    o.name = "fdpet" + std::to_string(getpid() % 100000);
    netlab::Lab lab(o);
    names = {lab.host(0), lab.host(1), lab.station(), lab.name() + "-sw"};
    for (const auto& n : names) EXPECT_TRUE(ns_exists(n)) << n;
    EXPECT_EQ(lab.namespace_of("10.77.0.2"), lab.host(1));
    EXPECT_EQ(lab.namespace_of("10.77.0.254"), lab.station());
    EXPECT_EQ(lab.namespace_of("10.77.0.9"), "");
    EXPECT_NE(py_in(lab, lab.host(1), "import socket;print(socket.gethostbyname(socket.gethostname()) or '')").size(), 0u);
    EXPECT_EQ(received_of_1000(lab, "10.77.0.2"), 1000);  // no loss: every datagram arrives
    lab.set_loss(30);
    const int got = received_of_1000(lab, "10.77.0.2");
    EXPECT_GT(got, 600) << "30% loss";  // binomial(1000, 0.7): 700 +- 14.5; far tails only
    EXPECT_LT(got, 800) << "30% loss";
    EXPECT_EQ(lab.dropped(), 1000 - got);
    EXPECT_GT(received_of_1000(lab, "239.255.7.7"), 600) << "multicast crosses the bridge";
  }
  for (const auto& n : names) EXPECT_FALSE(ns_exists(n)) << n << " left behind";
}

TEST(Netlab, DroppedMulticastNeverArrivesButUnicastDoes) {
  REQUIRE_ROOT();
  netlab::LabOptions o;
  o.hosts = 2;
  o.drop_multicast = true;
  o.name = "fdpem" + std::to_string(getpid() % 100000);
  netlab::Lab lab(o);
  EXPECT_EQ(received_of_1000(lab, "239.255.7.7"), 0);
  EXPECT_EQ(received_of_1000(lab, "10.77.0.2"), 1000);
}

fdpe::netlab::Lab* netlab_test_never_destroyed = nullptr;  // see the test below

TEST(Netlab, AFailedConstructionLeavesNothingAndStaleLabsOfDeadProcessesAreRemoved) {
  REQUIRE_ROOT();
  // A dead PID: a child that has exited and been reaped.
  const pid_t dead = fork();
  if (dead == 0) _exit(0);
  ASSERT_GT(dead, 0);
  ASSERT_EQ(waitpid(dead, nullptr, 0), dead);
  // The prefix "fdpetst", not "fdpe": launchers of parallel tests remove stale "fdpe-<pid>-" labs.
  const std::string stale = "fdpetst-" + std::to_string(dead);
  netlab::LabOptions o;
  o.hosts = 1;
  o.name = stale;
  // As if its owner had been SIGKILLed: never destroyed. Held by a global with external linkage
  // (a store the compiler must keep), so that it stays reachable and LeakSanitizer does not
  // report it (make test-asan).
  netlab_test_never_destroyed = new netlab::Lab(o);
  ASSERT_TRUE(ns_exists(stale + "-h0"));
  // A lab of this (live) process with the same prefix stays.
  netlab::LabOptions mine;
  mine.name = "fdpetst-" + std::to_string(getpid());
  netlab::Lab alive(mine);
  const auto removed = netlab::Lab::remove_stale("fdpetst");
  EXPECT_FALSE(ns_exists(stale + "-h0"));
  EXPECT_FALSE(ns_exists(stale + "-sw"));
  EXPECT_EQ(removed.size(), 3u);
  EXPECT_TRUE(ns_exists(alive.host(0)));
  // Creating a lab over an existing name fails, and removes nothing of the other lab.
  EXPECT_THROW(netlab::Lab{mine}, netlab::LabError);
  EXPECT_TRUE(ns_exists(alive.host(0)));
}

// A lab named after this PID that exists already is a dead process's (its PID recycled): the
// default-named lab replaces it instead of failing.
TEST(Netlab, ALeftoverLabOfARecycledPidIsReplaced) {
  REQUIRE_ROOT();
  const std::string leftover = "fdpe-" + std::to_string(getpid()) + "-h7";
  runtime::SpawnOptions so;
  so.argv = {"ip", "netns", "add", leftover};
  so.search_path = true;
  ASSERT_EQ(runtime::Subprocess::spawn(so).wait(), 0);
  ASSERT_TRUE(ns_exists(leftover));
  {
    netlab::Lab lab{netlab::LabOptions{}};
    EXPECT_FALSE(ns_exists(leftover));
    EXPECT_TRUE(ns_exists(lab.host(0)));
  }
  EXPECT_FALSE(ns_exists("fdpe-" + std::to_string(getpid()) + "-h0"));
}
