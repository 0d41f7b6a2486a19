// fdpe-swarm: local launcher for a whole swarm on this host. See `fdpe-swarm up --help`.
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/deploy/deploy.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/service.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/security/security.hpp"
#include "results.hpp"
#include "swarm_app.hpp"

namespace {

namespace fs = std::filesystem;

/// What to put before a message that does not name its own file: the config's path (a
/// ConfigError names its file and line, a DatasetError its file, line and column).
std::string context_of(const std::exception& e, const std::string& config_path) {
  if (dynamic_cast<const fdpe::config::ConfigError*>(&e) != nullptr) return "";
  if (dynamic_cast<const fdpe::problem::DatasetError*>(&e) != nullptr) return "";
  if (dynamic_cast<const fdpe::core::Error*>(&e) != nullptr) return config_path;
  return "";
}

/// The launcher's own log options (--log-level, --log-format), valid after any subcommand.
struct LogArgs {
  std::string level = "info";
  std::string format = "auto";
};

// ---- up -----------------------------------------------------------------------------------------

struct UpArgs {
  fdpe::services::SwarmOptions opts;
  bool no_compare = false;
  bool no_progress = false;
  std::string restart = "no";
};

CLI::App* add_up(CLI::App& cli, UpArgs& a) {
  auto* up = cli.add_subcommand("up", "start fdpe-datagen and K fdpe-agent processes, wait, gather results");
  auto& opts = a.opts;
  up->add_option("config", opts.config_path, "swarm YAML config")->required();
  up->add_option("-o,--out", opts.results_dir, "results folder (overrides output.dir)");
  up->add_option("--agent-bin", opts.agent_bin, "fdpe-agent executable");
  up->add_option("--datagen-bin", opts.datagen_bin, "fdpe-datagen executable");
  up->add_option("--participant-id-base", opts.participant_id_base,
                 "fixed RTPS participant ids from this base (automatic above 90 agents)");
  up->add_option("--restart", a.restart, "restart policy for failed processes: no | on-failure (not after exit 2, 4, 5, 7)")
      ->check(CLI::IsMember({"no", "on-failure"}));
  up->add_option("--max-restarts", opts.max_restarts, "restarts per process under --restart on-failure (default 5)");
  up->add_option("--chaos-kills", opts.chaos_kills, "SIGKILL this many agents at random moments (needs --restart on-failure)");
  up->add_option("--chaos-seed", opts.chaos_seed, "seed of the chaos kills (which agents, when)");
  up->add_option("--chaos-agents", opts.chaos_agents, "only these agents may be killed (default: any)")->delimiter(',');
  up->add_option("--stop-timeout", opts.stop_timeout_s, "seconds between SIGTERM and SIGKILL when stopping (default 10)");
  up->add_option("--hosts", opts.hosts,
                 "run over N network namespaces joined by a bridge (agent k on host k % N; needs root and "
                 "dds.interfaces: all); removed at the end")
      ->check(CLI::Range(1, 253));
  up->add_option("--loss", opts.loss_percent, "with --hosts: drop this percentage of UDP datagrams on every host's input")
      ->check(CLI::Range(0.0, 99.99));
  up->add_flag("--drop-multicast", opts.drop_multicast, "with --hosts: no multicast between hosts (use dds.discovery_servers)");
  up->add_option("--discovery-server-bin", opts.discovery_server_bin,
                 "Discovery Server program for dds.discovery_servers at the lab's addresses (default fast-discovery-server)");
  up->add_flag("--resume", opts.resume, "keep the agents' checkpoints of an interrupted session and continue it");
  up->add_flag("--no-compare", a.no_compare, "skip the bit-for-bit check against the in-process simulator");
  up->add_flag("--no-progress", a.no_progress, "no live progress lines");
  return up;
}

/// `fdpe-swarm up`: a config or start-up error is exit 2 (runtime::exit_on), as for every service.
int run_up(UpArgs a, const LogArgs& log) {
  using namespace fdpe;
  a.opts.compare_with_simulator = !a.no_compare;
  a.opts.restart_on_failure = a.restart == "on-failure";
  a.opts.progress = !a.no_progress;
  runtime::init_logging("fdpe-swarm", -1, log.level, log.format);
  std::optional<services::SwarmApp> app;
  try {
    app.emplace(config::load_config(a.opts.config_path), a.opts);
  } catch (const std::exception& e) {
    return runtime::exit_on("fdpe-swarm", e, runtime::Stage::kStarting, false, context_of(e, a.opts.config_path));
  }
  try {
    return app->run();
  } catch (const std::exception& e) {
    return runtime::exit_on("fdpe-swarm", e, runtime::Stage::kRunning, false, context_of(e, a.opts.config_path));
  }
}

// ---- check --------------------------------------------------------------------------------------

struct CheckArgs {
  std::string config;
  std::string results;
  std::vector<std::string> more;
};

CLI::App* add_check(CLI::App& cli, CheckArgs& a) {
  auto* check = cli.add_subcommand("check", "compare the results folder of a swarm run by systemd or compose with "
                                            "fdpe-sim, bit for bit, and write its report there");
  check->add_option("config", a.config, "the swarm's YAML config")->required();
  check->add_option("results", a.results, "its results folder (holding agents/agent-<k>.json), where the report goes")->required();
  check->add_option("more", a.more, "more results folders to gather agents/agent-<k>.* from first (systemd: "
                                    "/var/lib/fdpe/agent-*/results)");
  return check;
}

int run_check(const CheckArgs& a, const LogArgs& log) {
  using namespace fdpe;
  runtime::init_logging("fdpe-swarm", -1, log.level, log.format);
  return services::check_results(config::load_config(a.config), a.results, a.more);
}

// ---- systemd ------------------------------------------------------------------------------------

struct SystemdArgs {
  std::string config;
  std::string dir;
  std::string config_path;
};

CLI::App* add_systemd(CLI::App& cli, SystemdArgs& a) {
  auto* systemd = cli.add_subcommand("systemd", "write fdpe-swarm.target (fdpe-datagen + all K agents) and unit drop-ins "
                                                "whose timeouts fit this config into DIR, e.g. /etc/systemd/system");
  systemd->add_option("config", a.config, "the swarm's YAML config")->required();
  systemd->add_option("dir", a.dir, "unit folder to write into")->required();
  systemd->add_option("--config-path", a.config_path, "where the units read the YAML (default: its absolute path)");
  return systemd;
}

int run_systemd(const SystemdArgs& a) {
  using namespace fdpe;
  const auto cfg = config::load_config(a.config);
  dds::check_security_decision(cfg.dds);  // the units' agents would refuse to start
  const std::string path = a.config_path.empty() ? fs::absolute(a.config).lexically_normal().string() : a.config_path;
  for (const auto& [name, text] : deploy::systemd_units(cfg, path)) {
    const fs::path f = fs::path(a.dir) / name;
    fs::create_directories(f.parent_path());
    std::ofstream o(f);
    o << text;
    if (!o.flush()) throw std::runtime_error("cannot write " + f.string());
    std::printf("%s\n", f.c_str());
  }
  return runtime::kExitOk;
}

// ---- compose ------------------------------------------------------------------------------------

struct ComposeArgs {
  std::string config;
  std::string output;
  fdpe::deploy::ComposeOptions cp;
};

CLI::App* add_compose(CLI::App& cli, ComposeArgs& a) {
  auto& cp = a.cp;
  auto* compose = cli.add_subcommand("compose", "write a docker-compose file for this swarm: one container per agent "
                                                "and one for fdpe-datagen (docker/README.md)");
  compose->add_option("config", a.config, "the swarm's YAML config (mounted into every container)")->required();
  compose->add_option("-o,--output", a.output, "compose file to write (default: stdout)");
  compose->add_option("--image", cp.image, "image of every service (default fdpe:latest)");
  compose->add_option("--build-context", cp.build_context, "add a build section with this context (relative to the compose file)");
  compose->add_option("--subnet", cp.subnet, "with dds.security: the bridge's /24, datagen at .2, agent k at .(10+k) "
                                             "(default 10.211.0.0/24)");
  compose->add_option("--max-restarts", cp.max_restarts, "restart: on-failure:N, 1..1000 (default 5; Docker reads 0 as no limit)")
      ->check(CLI::Range(1, 1000));
  return compose;
}

/// `fdpe-swarm compose`: the compose file, and under security each container's key copy.
/// `command_line`: the launcher's, recorded in the file.
int run_compose(const ComposeArgs& a, const std::string& command_line) {
  using namespace fdpe;
  const auto cfg = config::load_config(a.config);
  deploy::ComposeOptions cp = a.cp;
  const fs::path base = a.output.empty() ? fs::current_path() : fs::absolute(a.output).parent_path();
  // Paths relative to the compose file; compose reads a bare name as a named volume.
  auto relative = [&](const fs::path& p) {
    std::string r = fs::absolute(p).lexically_normal().lexically_relative(base.lexically_normal()).string();
    return r.rfind("../", 0) == 0 ? r : "./" + r;
  };
  cp.config_mount = relative(a.config);
  cp.command_line = command_line;
  // Under security: the public files from the security folder, and each container's key as a
  // copy that the image's user alone can read, beside the compose file.
  const bool secure = cfg.dds.security == config::DdsConfig::Security::kOn;
  if (secure && a.output.empty())
    throw config::ConfigError("compose: with dds.security on, give -o FILE: each container's key is copied beside it");
  if (secure) {
    cp.security_mount = relative(cfg.dds.security_dir);
    cp.secrets_mount = "./fdpe-secrets";
  }
  const std::string text = deploy::compose_file(cfg, cp);
  if (secure) deploy::write_container_keys(cfg, base / "fdpe-secrets", deploy::kContainerUid);
  if (a.output.empty()) {
    std::cout << text;
    return runtime::kExitOk;
  }
  std::ofstream o(a.output);
  o << text;
  if (!o.flush()) throw std::runtime_error("cannot write " + a.output);
  return runtime::kExitOk;
}

std::string command_line_of(int argc, char** argv) {
  std::string command_line = "fdpe-swarm";
  for (int i = 1; i < argc; ++i) command_line += std::string(" ") + argv[i];
  return command_line;
}

// ---- certs --------------------------------------------------------------------------------------

struct CertsArgs {
  std::string config;
  std::string dir;
  std::string ca;
  std::string not_before;
  std::string passphrase_file;
  fdpe::security::GenerateOptions ct;
};

CLI::App* add_certs(CLI::App& cli, CertsArgs& a) {
  auto& ct = a.ct;
  auto* certs = cli.add_subcommand("certs", "write DDS-Security certificates, governance and per-participant permissions "
                                            "for this swarm into DIR (set dds.security: DIR; docs/security.md)");
  certs->add_option("config", a.config, "the swarm's YAML config (domain, agents, topology)")->required();
  certs->add_option("dir", a.dir, "the folder to deploy (created; its CAs are reused when present)")->required();
  certs->add_option("--ca", a.ca, "the offline CA folder: the CA keys and the records of issued and revoked "
                                  "certificates (default DIR-ca); keep it off the robots");
  certs->add_option("--days", ct.days, "validity of the issued certificates and permissions (default 365)")
      ->check(CLI::Range(1L, 36500L));
  certs->add_option("--only", ct.only, "issue only these identities (agent-<k>, datagen, monitor), with the folder's CAs")
      ->delimiter(',');
  certs->add_option("--not-before", a.not_before, "start of the validity, UTC YYYY-MM-DDTHH:MM:SSZ (default: an hour ago)");
  certs->add_option("--revoke", ct.revoke, "revoke every certificate of these identities and write DIR/identity_crl.pem "
                                           "(issues none)")
      ->delimiter(',');
  certs->add_option("--passphrase-file", a.passphrase_file, "encrypt the identities' private keys with the passphrase in "
                                                            "this file (its first line); the participants then need it");
  certs->add_flag("--renew-crl", ct.renew_crl, "only re-sign DIR/identity_crl.pem with a new expiry (issues none)");
  certs->add_option("--crl-days", ct.crl_days, "validity of the CRL written (default 30): renew it before then")
      ->check(CLI::Range(1L, 3650L));
  return certs;
}

/// `fdpe-swarm certs`: issue, renew or revoke (docs/security.md).
int run_certs(const CertsArgs& a) {
  using namespace fdpe;
  const auto cfg = config::load_config(a.config);
  security::GenerateOptions ct = a.ct;
  if (!a.not_before.empty()) {
    std::tm tm{};
    const char* end = strptime(a.not_before.c_str(), "%Y-%m-%dT%H:%M:%SZ", &tm);
    if (end == nullptr || *end != '\0')
      throw config::ConfigError("--not-before: '" + a.not_before + "' is not a UTC time YYYY-MM-DDTHH:MM:SSZ");
    ct.not_before = timegm(&tm);
  }
  ct.ca_dir = a.ca;
  if (!a.passphrase_file.empty()) {
    std::ifstream pf(a.passphrase_file);
    if (!pf || !std::getline(pf, ct.passphrase)) throw config::ConfigError("--passphrase-file: cannot read " + a.passphrase_file);
    if (!ct.passphrase.empty() && ct.passphrase.back() == '\r') ct.passphrase.pop_back();
    if (ct.passphrase.size() < 8)
      throw config::ConfigError("--passphrase-file: the passphrase in " + a.passphrase_file + " has fewer than 8 characters");
  }
  const auto rep = security::generate(cfg, a.dir, ct);
  if (!rep.revoked.empty())
    std::printf("revoked %s\n", CLI::detail::join(rep.revoked, ",").c_str());
  else if (!ct.renew_crl)
    std::printf("%s %s: %zu files (%s), identities: %s\n", rep.created_cas ? "created" : "updated", a.dir.c_str(),
                rep.written.size(), rep.created_cas ? "new CAs" : "its CAs reused",
                ct.only.empty() ? "all" : CLI::detail::join(ct.only, ",").c_str());
  if (rep.crl_next_update != 0)
    std::printf("%s/identity_crl.pem expires %s: copy it to every robot's folder and restart them; renew it before "
                "then with --renew-crl\n",
                a.dir.c_str(), security::format_utc(rep.crl_next_update).c_str());
  std::printf("deploy %s (no CA key inside); keep the offline CA folder %s off the robots\n", a.dir.c_str(),
              rep.ca_dir.c_str());
  return runtime::kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-swarm: run an FDPE swarm of real processes on this host, check a swarm's results, or write\n"
               "its systemd units and docker-compose file.\n"
               "Exit codes: 0 ok (and bit-identical to fdpe-sim), 1 error or mismatch, 2 bad config, "
               "5 stopped by SIGINT/SIGTERM, 6 a launched process failed (for good, after its restarts) or "
               "an agent's results are missing or unfinished."};
  cli.require_subcommand(1);
  cli.fallthrough();  // options of the launcher itself (--log-level) may follow "up CONFIG" too
  UpArgs up;
  CheckArgs check;
  SystemdArgs systemd;
  ComposeArgs compose;
  CertsArgs certs;
  LogArgs log;
  add_up(cli, up);  // the subcommand when none of the others was given
  const CLI::App* check_cmd = add_check(cli, check);
  const CLI::App* systemd_cmd = add_systemd(cli, systemd);
  const CLI::App* compose_cmd = add_compose(cli, compose);
  const CLI::App* certs_cmd = add_certs(cli, certs);
  runtime::add_log_level_option(cli, log.level, log.format);
  runtime::add_version_flag(cli, "fdpe-swarm");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  try {
    if (*check_cmd) return run_check(check, log);
    if (*systemd_cmd) return run_systemd(systemd);
    if (*certs_cmd) return run_certs(certs);
    if (*compose_cmd) return run_compose(compose, command_line_of(argc, argv));
  } catch (const std::exception& e) {  // each subcommand runs to its end or fails
    return runtime::exit_on("fdpe-swarm", e, runtime::Stage::kRunning);
  }
  return run_up(std::move(up), log);
}
