#pragma once
// Network namespaces as hosts: a swarm spread over N "hosts" on one machine, joined by a bridge,
// with UDP between them, and optional packet loss and multicast filtering (nftables inside each
// host; the kernel's netem is not needed). Used by `fdpe-swarm up --hosts N` and by the tests
// and benchmarks of lossy links. Nothing in the calling (root) namespace changes: the bridge
// lives in a namespace of its own, and only addresses of the lab's own subnet are used.
//
//   bridge namespace <name>-sw: br0, one veth port per host (p<i>) and one for the station (pst)
//   host i:        namespace <name>-h<i>, eth0 = 10.77.0.<i+1>/24, lo, route 224.0.0.0/4 via eth0
//   station:       namespace <name>-st, eth0 = 10.77.0.254/24: the operator's console (the
//                  launcher's monitor, the data generator); never lossy
//
// Requires root (CAP_SYS_ADMIN and CAP_NET_ADMIN), iproute2 (`ip`) and nftables (`nft`).
#include <sys/types.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace fdpe::netlab {

/// A failed lab operation: what() names the command that failed and what it printed.
class LabError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct LabOptions {
  int hosts = 1;               ///< 1..253
  double loss_percent = 0.0;   ///< UDP datagrams dropped at random on every host's eth0 input, 0..100
  bool drop_multicast = false; ///< drop IPv4 multicast on every host's and the station's eth0, in and out
  /// Namespace prefix, at most 20 characters of [a-z0-9-]; empty = "fdpe-<pid>" (what
  /// remove_stale() recognises as the lab of process <pid>; namespaces of that name that exist
  /// already are a dead process's whose PID was recycled, and are removed first).
  std::string name;
};

/// The lab's network filter of one host (the nft ruleset text); pure, for tests and docs.
std::string host_ruleset(double loss_percent, bool drop_multicast);

/// Owns the namespaces it creates: the destructor deletes them all (also after a failed
/// constructor, which removes what it had made before throwing).
///
/// Thread safety: none; use from one thread. Processes still running inside a host when the lab
/// is destroyed lose their network: stop them first.
class Lab {
 public:
  /// Creates the bridge, the station and the hosts. Throws LabError (with the failing command
  /// and its stderr) or std::invalid_argument for options out of range.
  explicit Lab(LabOptions opts);
  ~Lab();
  Lab(const Lab&) = delete;
  Lab& operator=(const Lab&) = delete;

  int hosts() const { return opts_.hosts; }
  const std::string& name() const { return name_; }
  std::string host(int i) const;            ///< namespace name of host i
  static std::string address(int i);        ///< 10.77.0.<i+1>
  std::string station() const;              ///< the station's namespace
  static std::string station_address();     ///< 10.77.0.254
  /// The namespace that owns `ipv4` in this lab (a host or the station), or "" if none does.
  std::string namespace_of(const std::string& ipv4) const;
  /// Prefix that runs a program inside namespace `ns`: {"ip", "netns", "exec", ns}. `ip netns
  /// exec` execs in place, so the PID (and signals, pidfds) are the program's own.
  std::vector<std::string> exec_prefix(const std::string& ns) const;
  /// Replaces every host's filter (the multicast setting stays).
  void set_loss(double loss_percent);
  /// Datagrams dropped so far by the loss rules, summed over the hosts.
  long long dropped() const;

  /// Deletes namespaces "<prefix>-<pid>-*" whose process <pid> no longer runs (a lab whose owner
  /// was SIGKILLed). Returns the names removed. Safe while other labs run.
  static std::vector<std::string> remove_stale(const std::string& prefix = "fdpe");

 private:
  void remove_all() noexcept;
  LabOptions opts_;
  std::string name_;
  std::vector<std::string> created_;  // namespaces, in creation order
};

/// Moves the calling thread into network namespace `ns` (a name under /run/netns) until
/// destruction, then back. Sockets and threads created meanwhile stay in `ns`: create a DDS
/// participant inside the scope and it lives on that host.
class ScopedNetns {
 public:
  explicit ScopedNetns(const std::string& ns);  ///< throws LabError
  ~ScopedNetns();
  ScopedNetns(const ScopedNetns&) = delete;
  ScopedNetns& operator=(const ScopedNetns&) = delete;

 private:
  int original_ = -1;
};

}  // namespace fdpe::netlab
