#include "fdpe/deploy/deploy.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

namespace fdpe::deploy {

namespace {

constexpr long kStartMargin = 30, kStopMargin = 15, kMinWatchdog = 2, kMaxWatchdog = 10;

std::string num(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

/// `text` in double quotes with " and \ backslash-escaped (YAML double-quoted scalars and
/// systemd's quoting alike); `unit_file` also doubles %, which starts a specifier in a unit.
std::string quoted(const std::string& text, bool unit_file) {
  std::string q = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') q += '\\';
    if (unit_file && c == '%') q += '%';
    q += c;
  }
  return q + "\"";
}

/// Environment="NAME=value" (systemd.exec(5)).
std::string env_assignment(const std::string& name, const std::string& value) {
  return quoted(name + "=" + value, true);
}

/// YAML double-quoted scalar.
std::string yq(const std::string& s) { return quoted(s, false); }

}  // namespace

std::vector<std::string> check_unit_timeouts(const UnitTimeouts& t, const config::DdsConfig& d) {
  std::vector<std::string> bad;
  const double start_min = 2 * d.start_timeout_s + kStartMargin;
  if (t.start_s < start_min)
    bad.push_back("TimeoutStartSec=" + std::to_string(t.start_s) + " is below 2 x dds.start_timeout_s (" +
                  num(d.start_timeout_s) + ") + " + std::to_string(kStartMargin) + " = " + num(start_min));
  const double wd_max = std::min(d.iteration_timeout_s, d.rejoin_timeout_s) / 3;
  if (t.watchdog_s < kMinWatchdog || t.watchdog_s > wd_max)
    bad.push_back("WatchdogSec=" + std::to_string(t.watchdog_s) + " is outside " + std::to_string(kMinWatchdog) +
                  " .. min(dds.iteration_timeout_s " + num(d.iteration_timeout_s) + ", dds.rejoin_timeout_s " +
                  num(d.rejoin_timeout_s) + ") / 3 = " + num(wd_max));
  if (t.abort_s < 1 || t.abort_s > t.watchdog_s)
    bad.push_back("TimeoutAbortSec=" + std::to_string(t.abort_s) + " is outside 1 .. WatchdogSec (" +
                  std::to_string(t.watchdog_s) + ")");
  const double limit_max = kStartLimitBurst * (d.start_timeout_s + kRestartSec);
  if (t.start_limit_interval_s < 1 || t.start_limit_interval_s >= limit_max)
    bad.push_back("StartLimitIntervalSec=" + std::to_string(t.start_limit_interval_s) + " is not below StartLimitBurst (" +
                  std::to_string(kStartLimitBurst) + ") x (dds.start_timeout_s (" + num(d.start_timeout_s) +
                  ") + RestartSec (" + std::to_string(kRestartSec) + ")) = " + num(limit_max));
  const double stop_min = d.end_timeout_s + kStopMargin;
  if (t.stop_s < stop_min)
    bad.push_back("TimeoutStopSec=" + std::to_string(t.stop_s) + " is below dds.end_timeout_s (" + num(d.end_timeout_s) +
                  ") + " + std::to_string(kStopMargin) + " = " + num(stop_min));
  return bad;
}

UnitTimeouts unit_timeouts_for(const config::DdsConfig& d, const std::string& source) {
  UnitTimeouts t;
  t.start_s = static_cast<long>(std::ceil(2 * d.start_timeout_s + kStartMargin));
  t.stop_s = static_cast<long>(std::ceil(d.end_timeout_s + kStopMargin));
  t.watchdog_s =
      std::min(kMaxWatchdog, static_cast<long>(std::floor(std::min(d.iteration_timeout_s, d.rejoin_timeout_s) / 3)));
  if (t.watchdog_s < kMinWatchdog)
    throw config::ConfigError(source + ": dds.iteration_timeout_s (" + num(d.iteration_timeout_s) +
                              ") and dds.rejoin_timeout_s (" + num(d.rejoin_timeout_s) +
                              ") must both be >= 6 for a systemd watchdog of at least 2 s");
  t.abort_s = t.watchdog_s;
  t.start_limit_interval_s = std::min(
      600L, static_cast<long>(std::ceil(kStartLimitBurst * (d.start_timeout_s + kRestartSec))) - 1);
  return t;
}

namespace {
/// dds.security's folder as a process that reads the YAML at `config_path` sees it (a unit, a
/// container): a folder given relative to the YAML moves with
/// it to `config_path`; "" without security.
std::string security_dir_seen_from(const config::Config& cfg, const std::string& config_path) {
  if (cfg.dds.security != config::DdsConfig::Security::kOn) return {};
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(cfg.dds.security_dir).lexically_normal();
  const fs::path yaml_dir = fs::absolute(cfg.source).parent_path().lexically_normal();
  const fs::path rel = dir.lexically_relative(yaml_dir);
  const bool below_yaml = !rel.empty() && *rel.begin() != "..";
  return below_yaml ? (fs::path(config_path).parent_path() / rel).lexically_normal().string() : dir.string();
}
}  // namespace

std::map<std::string, std::string> systemd_units(const config::Config& cfg, const std::string& config_path) {
  if (config_path.empty() || config_path.front() != '/')
    throw config::ConfigError("the units' config path must be absolute (got \"" + config_path + "\")");
  if (cfg.dds.participant_profile == "fdpe_participant_shm")
    throw config::ConfigError(cfg.source + ": dds.participant_profile fdpe_participant_shm cannot serve the units: each "
                              "agent runs as a user of its own (DynamicUser=), and they cannot share memory; use "
                              "fdpe_participant (UDP on loopback) or fdpe_participant_lan");
  const int K = cfg.swarm.agents;
  const UnitTimeouts t = unit_timeouts_for(cfg.dds, cfg.source);
  const std::string header = "# Generated by `fdpe-swarm systemd` for swarm \"" + cfg.swarm.run_id + "\" (" +
                             std::to_string(K) + " agents) in\n# " + config_path +
                             ". Do not edit: re-run it after changing swarm.agents or the dds\n"
                             "# timeouts, then `systemctl daemon-reload`.\n";
  std::map<std::string, std::string> files;
  std::ostringstream target;
  target << header << "[Unit]\n"
         << "Description=FDPE swarm " << cfg.swarm.run_id << ": fdpe-datagen and agents 0.." << K - 1 << " on this host\n"
         << "Wants=fdpe-datagen.service\n";
  for (int k = 0; k < K; k += 10) {
    target << "Wants=";
    for (int j = k; j < std::min(K, k + 10); ++j) target << (j > k ? " " : "") << "fdpe-agent@" << j << ".service";
    target << "\n";
  }
  target << "\n[Install]\nWantedBy=multi-user.target\n";
  files["fdpe-swarm.target"] = target.str();

  std::ostringstream agent;
  agent << header << "[Unit]\nStartLimitIntervalSec=" << t.start_limit_interval_s << "\n\n[Service]\n"
        << "Environment=" << env_assignment("FDPE_CONFIG", config_path) << "\n"
        << "# dds.start_timeout_s " << num(cfg.dds.start_timeout_s) << ", iteration_timeout_s "
        << num(cfg.dds.iteration_timeout_s) << ", rejoin_timeout_s " << num(cfg.dds.rejoin_timeout_s)
        << ", end_timeout_s " << num(cfg.dds.end_timeout_s) << "\n"
        << "TimeoutStartSec=" << t.start_s << "\nWatchdogSec=" << t.watchdog_s << "\nTimeoutAbortSec=" << t.abort_s
        << "\nTimeoutStopSec=" << t.stop_s << "\n";
  // Under DDS-Security each unit gets its own private key as a credential (docs/security.md):
  // systemd reads it as root and hands it to that unit alone, in $CREDENTIALS_DIRECTORY/fdpe-key.
  const std::string sec = security_dir_seen_from(cfg, config_path);
  std::string sec_unit;  // % starts a specifier in a unit file
  for (char c : sec) sec_unit += c == '%' ? std::string("%%") : std::string(1, c);
  auto credential = [&](const std::string& identity) {
    return sec.empty() ? std::string()
                       : "# DDS-Security: this unit's key alone (the participant reads $CREDENTIALS_DIRECTORY/fdpe-key)\n"
                         "LoadCredential=fdpe-key:" + sec_unit + "/" + identity + "/key.pem\n";
  };
  agent << credential("agent-%i");
  files["fdpe-agent@.service.d/50-fdpe-swarm.conf"] = agent.str();
  std::ostringstream datagen;
  datagen << header << "[Service]\n"
          << "Environment=" << env_assignment("FDPE_CONFIG", config_path) << "\n"
          << "WatchdogSec=" << t.watchdog_s << "\nTimeoutAbortSec=" << t.abort_s << "\nTimeoutStopSec=" << t.stop_s
          << "\n" << credential("datagen");
  files["fdpe-datagen.service.d/50-fdpe-swarm.conf"] = datagen.str();
  return files;
}

std::string compose_file(const config::Config& cfg, const ComposeOptions& o) {
  const auto& profile = cfg.dds.participant_profile;
  if (profile == "fdpe_participant" || profile == "fdpe_participant_shm")
    throw config::ConfigError(cfg.source + ": dds.participant_profile " + profile +
                              " cannot reach other containers (" +
                              (profile == "fdpe_participant" ? "loopback only" : "shared memory and loopback") +
                              "); use fdpe_participant_lan (UDP on every interface) for compose");
  // Containers talk over a bridge: no swarm there without a security decision (docs/security.md).
  if (cfg.dds.security == config::DdsConfig::Security::kUnset)
    throw config::ConfigError(cfg.source + ": compose containers talk over a network and dds.security is not set: make "
                              "certificates with `fdpe-swarm certs CONFIG DIR` and set dds.security: DIR, or set "
                              "dds.security: off to run without DDS-Security (docs/security.md)");
  if (o.config_mount.empty()) throw config::ConfigError("compose: the config's path on the Docker host is empty");
  if (o.max_restarts < 1)  // Docker reads on-failure:0 as "no limit"
    throw config::ConfigError("compose: --max-restarts must be >= 1 (got " + std::to_string(o.max_restarts) + ")");
  const int K = cfg.swarm.agents;
  const UnitTimeouts t = unit_timeouts_for(cfg.dds, cfg.source);
  const std::string state = kContainerState;
  const bool secure = cfg.dds.security == config::DdsConfig::Security::kOn;
  // Under security: fixed addresses for unicast discovery (multicast stalls secure starts in
  // Fast DDS 2.9.1), each container's identity mounted file by file, its key as a secret.
  std::string base, peers;
  if (secure) {
    if (o.security_mount.empty() || o.secrets_mount.empty())
      throw config::ConfigError("compose: with dds.security on, the security folder and the key copies need a place "
                                "beside the compose file (give -o FILE)");
    const auto slash = o.subnet.find("/24");
    if (slash == std::string::npos || slash + 3 != o.subnet.size() || o.subnet.compare(slash - 2, 2, ".0") != 0)
      throw config::ConfigError("compose: --subnet must be a /24 network A.B.C.0/24 (got \"" + o.subnet + "\")");
    base = o.subnet.substr(0, slash - 1);
    if (K > 240) throw config::ConfigError("compose: a secure compose swarm holds at most 240 agents on its /24 (got " + std::to_string(K) + ")");
    peers = base + "2";
    for (int k = 0; k < K; ++k) peers += "," + base + std::to_string(10 + k);
  }
  const std::string container_security = secure ? security_dir_seen_from(cfg, kContainerConfig) : std::string();
  namespace fs = std::filesystem;
  const bool crl = secure && fs::exists(fs::path(cfg.dds.security_dir) / "identity_crl.pem");
  // The volumes, network and secrets of one service: its own state volume, the config, and
  // under security the shared public files and its identity (the key is a secret).
  auto service = [&](const std::string& name, const std::string& identity, const std::string& address) {
    std::ostringstream v;
    v << "    volumes:\n      - fdpe-" << name << ":" << state << "\n"
      << "      - " << yq(o.config_mount + ":" + kContainerConfig + ":ro") << "\n";
    if (secure) {
      std::vector<std::string> files = {"identity_ca.pem", "permissions_ca.pem", "governance.p7s"};
      if (crl) files.emplace_back("identity_crl.pem");
      files.push_back(identity + "/cert.pem");
      files.push_back(identity + "/permissions.p7s");
      for (const auto& f : files)
        v << "      - " << yq(o.security_mount + "/" + f + ":" + container_security + "/" + f + ":ro") << "\n";
      v << "    secrets:\n      - {source: " << identity << "-key, target: fdpe-key}\n"
        << "    networks:\n      fdpe: {ipv4_address: " << address << "}\n";
    }
    return v.str();
  };
  std::ostringstream y;
  y << "# Generated by `" << (o.command_line.empty() ? "fdpe-swarm compose" : o.command_line) << "`: do not edit, re-run it.\n"
    << "# Swarm \"" << cfg.swarm.run_id << "\": fdpe-datagen and " << K
    << " agents, one container each, on one bridge network (UDP,\n"
    << "# " << (secure ? "DDS-Security, unicast discovery to fixed addresses" : "multicast discovery") << "; DDS domain "
    << cfg.dds.domain << "). State and results: a volume per service,\n"
    << "# mounted into it alone (fdpe-agent-<k>, fdpe-datagen: " << state << "). Logs: `docker-compose logs -f`.\n"
    << "# restart: on-failure:" << o.max_restarts
    << " restarts any non-zero exit, including 2 (bad config) and 4 (diverged), which\n"
    << "# a restart cannot mend: compose cannot exclude exit codes, so the count bounds them.\n"
    << "# A killed agent resumes from its checkpoint in the volume. docker/README.md has the details.\n";
  y << "x-fdpe: &fdpe\n  image: " << yq(o.image) << "\n";
  if (!o.build_context.empty())
    y << "  build:\n    context: " << yq(o.build_context) << "\n    dockerfile: " << yq(o.dockerfile) << "\n";
  y << "  environment:\n    FDPE_HEALTH_FILE: " << kContainerHealthFile << "\n";
  // The participant takes its key from $CREDENTIALS_DIRECTORY/fdpe-key: here, the secret.
  if (secure) y << "    CREDENTIALS_DIRECTORY: /run/secrets\n";
  y << ""
    << "  restart: \"on-failure:" << o.max_restarts << "\"\n"
    << "  stop_signal: SIGTERM\n"
    << "  stop_grace_period: " << t.stop_s << "s\n"
    << "  networks: [fdpe]\n"
    << "  healthcheck:\n"
    << "    # healthy while the process's own thread refreshes its health file (every "
    << "5 s, also while it waits)\n"
    << "    test: [\"CMD-SHELL\", \"test $$(( $$(date +%s) - $$(stat -c %Y " << kContainerHealthFile
    << ") )) -lt 30\"]\n"
    // The file is fresh within seconds of the start, waits included: a short grace suffices
    // (and a long one would hide a process that hangs early).
    << "    interval: 10s\n    timeout: 5s\n    retries: 3\n    start_period: 30s\n";
  y << "\nservices:\n";
  const std::string peer_args = secure ? ", --peers, \"" + peers + "\"" : std::string();
  y << "  datagen:\n    <<: *fdpe\n"
    << "    command: [fdpe-datagen, --config, " << kContainerConfig << ", --serve, --out, " << state << "/results" << peer_args
    << "]\n"
    << service("datagen", "datagen", base + "2");
  for (int k = 0; k < K; ++k) {
    y << "  agent-" << k << ":\n    <<: *fdpe\n"
      << "    command: [fdpe-agent, --config, " << kContainerConfig << ", --id, \"" << k << "\", --state-dir, " << state
      << "/agent-" << k << ", --out, " << state << "/results" << peer_args << "]\n"
      << "    depends_on: [datagen]\n"
      << service("agent-" + std::to_string(k), "agent-" + std::to_string(k), base + std::to_string(10 + k));
  }
  y << "\nnetworks:\n  fdpe:\n    driver: bridge\n";
  if (secure) y << "    ipam:\n      config:\n        - subnet: " << o.subnet << "\n";
  y << "volumes:\n  fdpe-datagen: {}\n";
  for (int k = 0; k < K; ++k) y << "  fdpe-agent-" << k << ": {}\n";
  if (secure) {
    // Each key copy is readable by the image's user alone: compose binds file secrets with the
    // host's owner and mode (write_container_keys).
    y << "secrets:\n  datagen-key: {file: " << yq(o.secrets_mount + "/datagen.key.pem") << "}\n";
    for (int k = 0; k < K; ++k)
      y << "  agent-" << k << "-key: {file: " << yq(o.secrets_mount + "/agent-" + std::to_string(k) + ".key.pem") << "}\n";
  }
  return y.str();
}


void write_container_keys(const config::Config& cfg, const std::filesystem::path& dir, unsigned uid) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw config::ConfigError(dir.string() + ": cannot create (" + ec.message() + ")");
  ::chmod(dir.c_str(), 0700);
  std::vector<std::string> ids = {"datagen"};
  for (int k = 0; k < cfg.swarm.agents; ++k) ids.push_back("agent-" + std::to_string(k));
  for (const auto& id : ids) {
    const fs::path from = fs::path(cfg.dds.security_dir) / id / "key.pem";
    const fs::path to = dir / (id + ".key.pem");
    std::ifstream in(from, std::ios::binary);
    if (!in) throw config::ConfigError(from.string() + ": cannot read (run `fdpe-swarm certs` first)");
    std::ostringstream text;
    text << in.rdbuf();
    ::unlink(to.c_str());
    const int fd = ::open(to.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0400);
    const std::string t = text.str();
    if (fd < 0 || ::write(fd, t.data(), t.size()) != static_cast<ssize_t>(t.size()) || ::fchown(fd, uid, uid) != 0 ||
        ::fchmod(fd, 0400) != 0) {
      const std::string err = std::strerror(errno);
      if (fd >= 0) ::close(fd);
      throw config::ConfigError(to.string() + ": cannot write it for the container's user " + std::to_string(uid) + " (" +
                                err + "; run as root)");
    }
    ::close(fd);
  }
}

}  // namespace fdpe::deploy
