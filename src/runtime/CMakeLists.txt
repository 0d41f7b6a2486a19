# fdpe_runtime: daemon glue shared by the services (structured logging, signals, files).
add_library(fdpe_runtime STATIC
  allocator.cpp
  log.cpp
  signals.cpp
  subprocess.cpp
  supervisor.cpp
  durable_file.cpp
  checkpoint_store.cpp
  state_dir.cpp
  notify.cpp
  teardown.cpp
  gnuplot.cpp
)
add_library(fdpe::runtime ALIAS fdpe_runtime)
target_include_directories(fdpe_runtime PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_runtime PUBLIC fdpe_version spdlog::spdlog nlohmann_json::nlohmann_json CLI11::CLI11 PRIVATE fdpe_flags)
find_package(Threads REQUIRED)
target_link_libraries(fdpe_runtime PUBLIC Threads::Threads)
target_link_libraries(fdpe_runtime PRIVATE OpenSSL::Crypto)  # SHA-256 of checkpoints
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
target_link_libraries(fdpe_runtime PRIVATE PkgConfig::SYSTEMD)  # sd_notify (runtime/notify.hpp)
