// Fuzzes the YAML configuration loader (docs/fuzzing.md): arbitrary text through
// config::parse_config, which load_config() runs on a file's content, and on an accepted config
// what the services compute from it first (canonical_text for the fingerprint, the state folder,
// theta_prior). ConfigError is the loader's one answer to bad input (config.hpp); any other
// exception, a crash or a sanitizer report is a finding.
#include <cstddef>
#include <cstdint>
#include <string>

#include "fdpe/config/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const fdpe::config::Config cfg = fdpe::config::parse_config(text, "fuzz.yaml");
    (void)fdpe::config::canonical_text(cfg);
    (void)fdpe::config::state_dir_of(cfg, 0);
    (void)fdpe::config::estimate_memory(cfg.swarm.agents, cfg.scenario.samples());
    (void)cfg.theta_prior(3);
  } catch (const fdpe::config::ConfigError&) {
  }
  return 0;
}
