#pragma once
// The life cycle every FDPE daemon shares: build the application object, map SIGINT/SIGTERM
// to its stop() (and STOPPING=1 for a service manager), run it, and turn exceptions into the
// documented exit codes. It also sets the allocator's thresholds first (runtime/allocator.hpp).
#include <cstdio>
#include <memory>
#include <string>

#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/allocator.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/notify.hpp"
#include "fdpe/runtime/signals.hpp"

namespace fdpe::runtime {

/// `make()` returns a std::unique_ptr<App> (App has int run() and a thread-safe void stop()).
/// A throw from make() is a config or start-up error: one line "<service>: <what>" on stderr
/// and kExitBadConfig. Signals are blocked (and handled on a thread) before run() starts any
/// library thread. Exceptions from run(): DivergenceError → kExitDiverged, other core::Error
/// (bad input such as a malformed dataset) → kExitBadConfig, anything else → kExitError; each
/// is logged and printed as one line.
template <typename Make>
int run_service(const std::string& service, Make make) {
  (void)keep_freed_memory();  // a refusal only costs speed
  decltype(make()) app;
  try {
    app = make();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", service.c_str(), e.what());
    return kExitBadConfig;
  }
  StopSignals signals([&app](int sig) {
    log_warn("signal", {{"signal", sig}, {"action", "stopping"}});
    notify::stopping("stopping on signal " + std::to_string(sig));
    app->stop();
  });
  try {
    return app->run();
  } catch (const core::DivergenceError& e) {
    log_error("diverged", {{"error", e.what()}});
    std::fprintf(stderr, "%s: %s\n", service.c_str(), e.what());
    return kExitDiverged;
  } catch (const core::Error& e) {
    log_error("bad_input", {{"error", e.what()}});
    std::fprintf(stderr, "%s: %s\n", service.c_str(), e.what());
    return kExitBadConfig;
  } catch (const std::exception& e) {
    log_error("fatal", {{"error", e.what()}});
    std::fprintf(stderr, "%s: %s\n", service.c_str(), e.what());
    return kExitError;
  }
}

}  // namespace fdpe::runtime
