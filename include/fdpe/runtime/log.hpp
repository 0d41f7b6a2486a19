#pragma once
// Structured logging for every FDPE service: one JSON object per line on stderr, so that a
// swarm is monitored from its logs (jq, journald, docker logs, Loki...). Every line carries
//   {"ts": ISO-8601 UTC, "level": ..., "service": ..., "agent": id or null, "event": ..., ...fields}
// On a terminal (format "auto", the default) the same lines are printed readably instead:
//   12:34:56.789 WARN  fdpe-agent[3] peer_lost neighbour=5 reason=liveliness_lost
// with the level in colour. Files, pipes, journald and containers always get JSON.
// Thread-safe (spdlog's multi-threaded sink).
#include <nlohmann/json.hpp>
#include <string>

namespace fdpe::runtime {

enum class Level { kDebug, kInfo, kWarn, kError };

/// Sets the service name and agent id stamped on every line, the minimum level ("debug",
/// "info", "warn", "error") and the format: "json", "text", or "auto" (text when stderr is a
/// terminal, else JSON). Call once at start-up; safe to call again in tests.
void init_logging(const std::string& service, int agent = -1, const std::string& level = "info",
                  const std::string& format = "auto");

/// Also writes every line, as JSON whatever the format, to `path` (truncated unless `append`):
/// fdpe-swarm keeps its own log beside the agents' logs. Throws std::runtime_error (spdlog's)
/// when the file cannot be opened.
void add_log_file(const std::string& path, bool append = false);

/// The text form of one JSON log line (what a terminal shows): local time, level, service[agent],
/// event, then key=value for every other field (strings bare unless they hold spaces or quotes,
/// objects and arrays as compact JSON). `colour` adds ANSI colour to the level.
std::string text_line(const nlohmann::json& line, bool colour);

/// Emits one line. `fields` must be a JSON object (or null); its keys are merged in.
void log(Level level, const std::string& event, const nlohmann::json& fields = nullptr);

inline void log_info(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kInfo, event, f); }
inline void log_warn(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kWarn, event, f); }
inline void log_error(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kError, event, f); }
inline void log_debug(const std::string& event, const nlohmann::json& f = nullptr) { log(Level::kDebug, event, f); }

}  // namespace fdpe::runtime
