#pragma once
// The service manager's notification protocol (sd_notify(3), libsystemd): READY, STATUS,
// WATCHDOG and STOPPING for the Type=notify units in services/systemd/, and a health file for
// container healthchecks. Every call does nothing when the process was not started with
// NOTIFY_SOCKET (or FDPE_HEALTH_FILE), so the services call them unconditionally.
#include <string>

namespace fdpe::runtime::notify {

/// True when $NOTIFY_SOCKET is set (a service manager listens).
bool enabled();
/// READY=1, with a STATUS= line when `status` is not empty.
void ready(const std::string& status = {});
/// STATUS=<line> (`systemctl status` shows it). Newlines are replaced by spaces.
void status(const std::string& line);
/// STOPPING=1 (with a STATUS= line when `status` is not empty).
void stopping(const std::string& status = {});
/// WATCHDOG=1, and touches $FDPE_HEALTH_FILE when set: call it from the thread whose progress
/// it vouches for.
void alive();

/// How often alive() should be called: half of the manager's WatchdogSec for this process
/// (sd_watchdog_enabled(3)); without a watchdog, health_interval_s() when $FDPE_HEALTH_FILE is
/// set; else 0 (never).
double keepalive_interval_s();
/// The health file's refresh period when no watchdog asks for faster: 5 s. A healthcheck calls
/// a health file older than a few of these stale (docker/README.md).
constexpr double health_interval_s() { return 5.0; }

}  // namespace fdpe::runtime::notify
