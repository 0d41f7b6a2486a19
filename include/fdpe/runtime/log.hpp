#pragma once
// Structured logging for every FDPE service: one JSON object per line on stderr, so that a
// swarm is monitored from its logs (jq, journald, docker logs, Loki...). Every line carries
//   {"ts": ISO-8601 UTC, "level": ..., "service": ..., "agent": id or null, "event": ..., ...fields}
// Thread-safe (spdlog's multi-threaded sink).
#include <nlohmann/json.hpp>
#include <string>

namespace fdpe::runtime {

enum class Level { kDebug, kInfo, kWarn, kError };

/// Sets the service name and agent id stamped on every line, and the minimum level
/// ("debug", "info", "warn", "error"). Call once at start-up; safe to call again in tests.
void init_logging(const std::string& service, int agent = -1, const std::string& level = "info");

/// Emits one line. `fields` must be a JSON object (or null); its keys are merged in.
void log(Level level, const std::string& event, const nlohmann::json& fields = nullptr);

inline void log_info(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kInfo, event, f); }
inline void log_warn(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kWarn, event, f); }
inline void log_error(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kError, event, f); }
inline void log_debug(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kDebug, event, f); }

}  // namespace fdpe::runtime
