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

/// Ends a service on `e`: one line "<service>: [<context>: ]<what>" on stderr, and with `log` a
/// log line whose event says which kind it was (diverged, bad_input, fatal). Returns
/// exit_code_of(e, stage), the one mapping every main uses.
inline int exit_on(const std::string& service, const std::exception& e, Stage stage, bool log = false,
                   const std::string& context = "") {
  const int code = exit_code_of(e, stage);
  if (log)
    log_error(code == kExitDiverged ? "diverged" : code == kExitBadConfig ? "bad_input" : "fatal", {{"error", e.what()}});
  if (context.empty()) {
    std::fprintf(stderr, "%s: %s\n", service.c_str(), e.what());
  } else {
    std::fprintf(stderr, "%s: %s: %s\n", service.c_str(), context.c_str(), e.what());
  }
  return code;
}

/// `make()` returns a std::unique_ptr<App> (App has int run() and a thread-safe void stop()).
/// A throw from make() (Stage::kStarting) or run() (kRunning) ends the service through exit_on()
/// (logged only from run(): a config error before logging starts is one line). Signals are blocked (and handled on a
/// thread) before run() starts any library thread.
template <typename Make>
int run_service(const std::string& service, Make make) {
  (void)keep_freed_memory();  // a refusal only costs speed
  decltype(make()) app;
  try {
    app = make();
  } catch (const std::exception& e) {
    return exit_on(service, e, Stage::kStarting);
  }
  StopSignals signals([&app](int sig) {
    log_warn("signal", {{"signal", sig}, {"action", "stopping"}});
    notify::stopping("stopping on signal " + std::to_string(sig));
    app->stop();
  });
  try {
    return app->run();
  } catch (const std::exception& e) {
    return exit_on(service, e, Stage::kRunning, true);
  }
}

}  // namespace fdpe::runtime
