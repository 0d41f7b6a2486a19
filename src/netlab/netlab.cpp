#include "fdpe/netlab/netlab.hpp"

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "fdpe/runtime/subprocess.hpp"

namespace fdpe::netlab {

namespace {

namespace fs = std::filesystem;

constexpr const char* kSubnet = "10.77.0.";
constexpr int kStationOctet = 254;
constexpr int kMaxHosts = 253;

/// Runs a command to completion; its output (stdout and stderr) is returned, or thrown with the
/// command line when it fails. `input` (if any) is the command's stdin.
std::string run(const std::vector<std::string>& argv, const std::string& input = "") {
  char out_name[] = "/tmp/fdpe-netlab-XXXXXX";
  const int out_fd = ::mkstemp(out_name);
  if (out_fd < 0) throw LabError(std::string("cannot create a temporary file: ") + std::strerror(errno));
  ::close(out_fd);
  std::string in_name;
  if (!input.empty()) {
    char name[] = "/tmp/fdpe-netlab-in-XXXXXX";
    const int fd = ::mkstemp(name);
    if (fd < 0) {
      ::unlink(out_name);
      throw LabError(std::string("cannot create a temporary file: ") + std::strerror(errno));
    }
    const bool ok = ::write(fd, input.data(), input.size()) == static_cast<ssize_t>(input.size());
    ::close(fd);
    in_name = name;
    if (!ok) {
      ::unlink(out_name);
      ::unlink(name);
      throw LabError("cannot write a temporary file");
    }
  }
  std::string cmd;
  for (const auto& a : argv) cmd += (cmd.empty() ? "" : " ") + a;
  int code = -1;
  try {
    runtime::SpawnOptions so;
    so.argv = argv;
    so.search_path = true;
    so.stdin_path = in_name.empty() ? "/dev/null" : in_name;
    so.stdout_path = out_name;
    so.stderr_to_stdout = true;
    code = runtime::Subprocess::spawn(so).wait();
  } catch (const std::exception& e) {
    ::unlink(out_name);
    if (!in_name.empty()) ::unlink(in_name.c_str());
    throw LabError(std::string(e.what()) + " (is iproute2/nftables installed?)");
  }
  std::ifstream f(out_name);
  std::stringstream ss;
  ss << f.rdbuf();
  ::unlink(out_name);
  if (!in_name.empty()) ::unlink(in_name.c_str());
  std::string out = ss.str();
  if (code != 0) {
    std::string one_line = out;
    for (char& c : one_line)
      if (c == '\n') c = ' ';
    while (!one_line.empty() && one_line.back() == ' ') one_line.pop_back();
    throw LabError(cmd + " failed (exit " + std::to_string(code) + "): " + one_line);
  }
  return out;
}

bool valid_name(const std::string& n) {
  if (n.empty() || n.size() > 20) return false;
  for (char c : n)
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-')) return false;
  return true;
}

void check_loss(double p) {
  if (!(p >= 0.0 && p <= 100.0))
    throw std::invalid_argument("packet loss must be in 0..100 percent (got " + std::to_string(p) + ")");
}

}  // namespace

std::string host_ruleset(double loss_percent, bool drop_multicast) {
  check_loss(loss_percent);
  // Loss in hundredths of a percent: numgen draws 0..9999 per packet. nft 1.0.6 wants each rule
  // and each closing brace on a line of its own.
  const long per_10000 = std::lround(loss_percent * 100.0);
  std::string t;
  t += "table inet fdpe_lab\n";  // so that the delete below never fails
  t += "delete table inet fdpe_lab\n";
  t += "table inet fdpe_lab {\n";
  t += "  chain in {\n";
  t += "    type filter hook input priority 0; policy accept;\n";
  if (drop_multicast) t += "    iifname \"eth0\" ip daddr 224.0.0.0/4 counter drop\n";
  if (per_10000 > 0)
    t += "    iifname \"eth0\" meta l4proto udp numgen random mod 10000 < " + std::to_string(per_10000) +
         " counter drop\n";
  t += "  }\n";
  t += "  chain out {\n";
  t += "    type filter hook output priority 0; policy accept;\n";
  if (drop_multicast) t += "    oifname \"eth0\" ip daddr 224.0.0.0/4 counter drop\n";
  t += "  }\n";
  t += "}\n";
  return t;
}

Lab::Lab(LabOptions opts) : opts_(std::move(opts)) {
  if (opts_.hosts < 1 || opts_.hosts > kMaxHosts)
    throw std::invalid_argument("hosts must be in 1.." + std::to_string(kMaxHosts) + " (got " +
                                std::to_string(opts_.hosts) + ")");
  check_loss(opts_.loss_percent);
  name_ = opts_.name.empty() ? "fdpe-" + std::to_string(::getpid()) : opts_.name;
  if (!valid_name(name_)) throw std::invalid_argument("lab name must be 1..20 characters of a-z, 0-9, - (got '" + name_ + "')");
  if (opts_.name.empty()) {
    // Named after this PID, a lab that exists already belongs to a dead process whose PID was
    // recycled (remove_stale() cannot tell it from ours): remove it.
    std::error_code ec;
    for (const auto& e : fs::directory_iterator("/run/netns", ec)) {
      const std::string n = e.path().filename().string();
      if (n.rfind(name_ + "-", 0) == 0) run({"ip", "netns", "del", n});
    }
  }
  try {
    const std::string sw = name_ + "-sw";
    run({"ip", "netns", "add", sw});
    created_.push_back(sw);
    run({"ip", "-n", sw, "link", "add", "br0", "type", "bridge"});
    run({"ip", "-n", sw, "link", "set", "br0", "up"});
    auto attach = [&](const std::string& ns, const std::string& port, const std::string& addr) {
      run({"ip", "netns", "add", ns});
      created_.push_back(ns);
      run({"ip", "link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port, "netns", sw});
      run({"ip", "-n", sw, "link", "set", port, "master", "br0", "up"});
      run({"ip", "-n", ns, "addr", "add", addr + "/24", "dev", "eth0"});
      run({"ip", "-n", ns, "link", "set", "lo", "up"});
      run({"ip", "-n", ns, "link", "set", "eth0", "up"});
      // No default route in a host: multicast (DDS discovery) needs its own.
      run({"ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0"});
    };
    attach(station(), "pst", station_address());
    if (opts_.drop_multicast)  // "multicast dropped in every namespace": the station's too (never lossy)
      run({"ip", "netns", "exec", station(), "nft", "-f", "-"}, host_ruleset(0.0, true));
    for (int i = 0; i < opts_.hosts; ++i) {
      attach(host(i), "p" + std::to_string(i), address(i));
      run({"ip", "netns", "exec", host(i), "nft", "-f", "-"}, host_ruleset(opts_.loss_percent, opts_.drop_multicast));
    }
  } catch (...) {
    remove_all();
    throw;
  }
}

Lab::~Lab() { remove_all(); }

void Lab::remove_all() noexcept {
  // Hosts first, the bridge last: deleting a namespace deletes its veth ends.
  for (auto it = created_.rbegin(); it != created_.rend(); ++it) {
    try {
      run({"ip", "netns", "del", *it});
    } catch (const std::exception& e) {
      std::fprintf(stderr, "fdpe netlab: %s\n", e.what());
    }
  }
  created_.clear();
}

std::string Lab::host(int i) const { return name_ + "-h" + std::to_string(i); }
std::string Lab::address(int i) { return kSubnet + std::to_string(i + 1); }
std::string Lab::station() const { return name_ + "-st"; }
std::string Lab::station_address() { return kSubnet + std::to_string(kStationOctet); }

std::string Lab::namespace_of(const std::string& ipv4) const {
  if (ipv4 == station_address()) return station();
  for (int i = 0; i < opts_.hosts; ++i)
    if (ipv4 == address(i)) return host(i);
  return "";
}

std::vector<std::string> Lab::exec_prefix(const std::string& ns) const { return {"ip", "netns", "exec", ns}; }

void Lab::set_loss(double loss_percent) {
  const std::string rules = host_ruleset(loss_percent, opts_.drop_multicast);
  for (int i = 0; i < opts_.hosts; ++i) run({"ip", "netns", "exec", host(i), "nft", "-f", "-"}, rules);
  opts_.loss_percent = loss_percent;
}

long long Lab::dropped() const {
  long long total = 0;
  const std::regex counter(R"(numgen random mod \d+ < \d+ counter packets (\d+))");
  for (int i = 0; i < opts_.hosts; ++i) {
    const std::string out = run({"ip", "netns", "exec", host(i), "nft", "list", "table", "inet", "fdpe_lab"});
    for (std::sregex_iterator m(out.begin(), out.end(), counter), end; m != end; ++m) total += std::stoll((*m)[1]);
  }
  return total;
}

std::vector<std::string> Lab::remove_stale(const std::string& prefix) {
  std::vector<std::string> removed;
  std::error_code ec;
  const std::regex pattern("^" + prefix + R"(-(\d+)-.*$)");
  for (const auto& e : fs::directory_iterator("/run/netns", ec)) {
    const std::string n = e.path().filename().string();
    std::smatch m;
    if (!std::regex_match(n, m, pattern)) continue;
    const long pid = std::stol(m[1]);
    if (pid <= 0 || ::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;
    try {
      run({"ip", "netns", "del", n});
      removed.push_back(n);
    } catch (const std::exception&) {
      // Another process removed it first.
    }
  }
  return removed;
}

ScopedNetns::ScopedNetns(const std::string& ns) {
  original_ = ::open("/proc/thread-self/ns/net", O_RDONLY | O_CLOEXEC);
  if (original_ < 0) throw LabError(std::string("cannot open this thread's network namespace: ") + std::strerror(errno));
  const std::string path = "/run/netns/" + ns;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    ::close(original_);
    throw LabError("cannot open network namespace " + path + ": " + std::strerror(err));
  }
  const int rc = ::setns(fd, CLONE_NEWNET);
  const int err = errno;
  ::close(fd);
  if (rc != 0) {
    ::close(original_);
    throw LabError("cannot enter network namespace " + ns + ": " + std::strerror(err));
  }
}

ScopedNetns::~ScopedNetns() {
  if (::setns(original_, CLONE_NEWNET) != 0)
    std::fprintf(stderr, "fdpe netlab: cannot return to the original network namespace: %s\n", std::strerror(errno));
  ::close(original_);
}

}  // namespace fdpe::netlab
