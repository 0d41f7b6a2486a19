cmake_minimum_required(VERSION 3.25)
project(fdpe VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 test-compiles a C program

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(FDPE_BUILD_TESTS "Build the unit and integration tests" ON)
option(FDPE_BUILD_BENCH "Build the Google Benchmark suite" ON)
option(FDPE_BUILD_DDS "Build the Fast DDS transport, agent and data generator" ON)
option(FDPE_WERROR "Treat warnings in FDPE's own code as errors" OFF)
option(FDPE_BUILD_FUZZERS "Build the libFuzzer fuzzers (tests/fuzz, docs/fuzzing.md); clang only" OFF)

# A fuzzing build instruments everything it compiles: the fuzzers link with
# -fsanitize=fuzzer (tests/fuzz), every library with coverage (fuzzer-no-link), and all of it with
# ASan and UBSan, where any undefined behaviour aborts (a finding) instead of printing and going
# on. Such a build directory is for fuzzing only (docs/fuzzing.md).
if(FDPE_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "FDPE_BUILD_FUZZERS needs clang for libFuzzer, but the C++ compiler is "
                        "${CMAKE_CXX_COMPILER_ID} (${CMAKE_CXX_COMPILER}): configure a fresh build directory "
                        "with CC=clang CXX=clang++ (Debian 12: make deps-fuzz installs clang and libclang-rt-14-dev)")
  endif()
  set(FDPE_SANITIZERS address,undefined)
  add_compile_options(-fsanitize=fuzzer-no-link,${FDPE_SANITIZERS} -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${FDPE_SANITIZERS})
endif()

# One set of flags for every FDPE target: bit-identical results between the simulator and the
# DDS swarm need identical floating-point code, so no -ffast-math and no FMA contraction.
add_library(fdpe_flags INTERFACE)
target_compile_options(fdpe_flags INTERFACE -Wall -Wextra -Wpedantic -ffp-contract=off -fno-fast-math)
if(FDPE_WERROR)
  target_compile_options(fdpe_flags INTERFACE -Werror)
endif()

# Sanitizers (docs/sanitizers.md): "address,undefined" or "thread" instruments every target of
# this project, the generated IDL code included; Fast DDS, Fast-CDR and the other Debian
# libraries stay uninstrumented. UBSan findings abort (no recovery), so a test fails on them.
set(FDPE_SANITIZE "" CACHE STRING "Sanitizers for FDPE's own code: empty, address,undefined or thread")
set_property(CACHE FDPE_SANITIZE PROPERTY STRINGS "" "address,undefined" "thread")
if(FDPE_SANITIZE)
  if(NOT FDPE_SANITIZE MATCHES "^(address,undefined|address|undefined|thread)$")
    message(FATAL_ERROR "FDPE_SANITIZE must be empty, address,undefined, address, undefined or thread (got ${FDPE_SANITIZE})")
  endif()
  add_compile_options(-fsanitize=${FDPE_SANITIZE} -fno-omit-frame-pointer)
  if(FDPE_SANITIZE MATCHES "undefined")
    add_compile_options(-fno-sanitize-recover=undefined)
  endif()
  add_link_options(-fsanitize=${FDPE_SANITIZE})
  # GCC's manual warns that sanitizers raise the rate of false -Wmaybe-uninitialized warnings
  # (gcc 12 -O2 -fsanitize=address flags libstdc++'s own std::regex automaton, netlab.cpp): off
  # in these builds only, so that -DFDPE_WERROR=ON still builds; the plain build keeps it.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    target_compile_options(fdpe_flags INTERFACE -Wno-maybe-uninitialized)
  endif()
  # The installed static fdpe::core is instrumented too: its consumers link the runtime.
  target_link_options(fdpe_flags INTERFACE -fsanitize=${FDPE_SANITIZE})
endif()
# Under TSan every executable links fdpe_tsan_clocklock: gcc 12's libtsan does not intercept
# pthread_mutex_clocklock, which Fast DDS's timed mutexes use, and would miss those locks
# (tests/sanitizers/tsan_clocklock.cpp says how and why). Build tree only: not installed.
if(FDPE_SANITIZE MATCHES "thread")
  add_library(fdpe_tsan_clocklock SHARED tests/sanitizers/tsan_clocklock.cpp)
  target_link_libraries(fdpe_flags INTERFACE $<BUILD_INTERFACE:fdpe_tsan_clocklock>)
endif()
# How many times slower the tests run in this build: every ctest TIMEOUT and every wait of the
# test support library (tests/support/process.hpp; FDPE_TEST_TIME_SCALE in the environment
# overrides it there) is multiplied by it. 3 under ASan + UBSan, 8 under TSan, else 1.
if(FDPE_SANITIZE MATCHES "thread")
  set(fdpe_default_time_scale 8)
elseif(FDPE_SANITIZE)
  set(fdpe_default_time_scale 3)
else()
  set(fdpe_default_time_scale 1)
endif()
set(FDPE_TEST_TIME_SCALE ${fdpe_default_time_scale} CACHE STRING "Test timeout multiplier (a whole number >= 1)")
if(NOT FDPE_TEST_TIME_SCALE MATCHES "^[1-9][0-9]*$")
  message(FATAL_ERROR "FDPE_TEST_TIME_SCALE must be a whole number >= 1 (got ${FDPE_TEST_TIME_SCALE})")
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)  # scenario.kind dataset: HDF5 logs (Debian: libhdf5-dev)

set(FDPE_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(src/version)
add_subdirectory(src/core)
add_subdirectory(src/config)
add_subdirectory(src/problem)
add_subdirectory(src/sim)
add_subdirectory(src/report)
add_subdirectory(src/runtime)
add_subdirectory(src/net)
add_subdirectory(src/agent)
add_subdirectory(src/deploy)
add_subdirectory(src/monitor)
add_subdirectory(src/netlab)
add_subdirectory(src/security)
if(FDPE_BUILD_DDS)
  find_package(fastcdr REQUIRED)
  find_package(fastrtps REQUIRED)
  add_subdirectory(idl)
  add_subdirectory(src/dds)
endif()
add_subdirectory(services)
if(FDPE_SANITIZE)
  # The installed fdpe::core of a sanitizer build is instrumented, and so must its consumers be:
  # Eigen allocates differently under ASan (__SANITIZE_ADDRESS__), and a matrix the core
  # allocates is freed in the consumer's code (bad-free otherwise, in the installed-tree test).
  target_compile_options(fdpe_core INTERFACE $<INSTALL_INTERFACE:-fsanitize=${FDPE_SANITIZE}>)
endif()

# ---- install: a Debian-style tree (docs/deployment.md) -------------------------------------
#   bin/                      fdpe-agent fdpe-datagen fdpe-monitor fdpe-sim fdpe-swarm
#   lib/systemd/system/       fdpe-agent@.service fdpe-datagen.service fdpe-swarm.target
#                             fdpe-discovery-server@.service
#   lib/sysusers.d/fdpe.conf  the user the units run as
#   share/fdpe/config/        the presets, with their DDS profiles in share/fdpe/config/dds/
#   etc/fdpe/                 swarm.yaml (the demo swarm, what the units read by default), dds/
#   lib/cmake/fdpe/, include/ find_package(fdpe) -> fdpe::core
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(DIRECTORY config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/fdpe/config COMPONENT fdpe)
install(FILES README.md CHANGELOG.md DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT fdpe)
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT fdpe FILES_MATCHING PATTERN "*.md")
install(FILES services/systemd/fdpe.sysusers DESTINATION lib/sysusers.d RENAME fdpe.conf COMPONENT fdpe)
# etc/fdpe and the units are placed at install time, so that `cmake --install build --prefix DIR`
# (and `make install PREFIX=DIR`) give a tree whose units point into DIR: the configuration
# goes to DIR/etc, or to /etc for the prefix /usr (as GNUInstallDirs does).
install(CODE "
  set(FDPE_PREFIX \"\${CMAKE_INSTALL_PREFIX}\")
  if(FDPE_PREFIX STREQUAL \"/usr\")
    set(SYSCONFDIR /etc)
  else()
    set(SYSCONFDIR \"\${FDPE_PREFIX}/etc\")
  endif()
  # The configuration is the operator's once installed: a reinstall keeps an existing one.
  if(NOT EXISTS \"\$ENV{DESTDIR}\${SYSCONFDIR}/fdpe/swarm.yaml\")
    file(INSTALL \"${CMAKE_CURRENT_SOURCE_DIR}/config/swarm-demo.yaml\" DESTINATION \"\${SYSCONFDIR}/fdpe\"
         RENAME swarm.yaml)
  endif()
  if(NOT EXISTS \"\$ENV{DESTDIR}\${SYSCONFDIR}/fdpe/dds/fdpe-profiles.xml\")
    file(INSTALL \"${CMAKE_CURRENT_SOURCE_DIR}/config/dds\" DESTINATION \"\${SYSCONFDIR}/fdpe\")
  endif()
  # Paths as the units write them: % starts a specifier (%% is a literal %), and a file:// URL
  # has no spaces.
  string(REPLACE % %% SYSCONFDIR \"\${SYSCONFDIR}\")
  string(REPLACE % %% BINDIR \"\${FDPE_PREFIX}/${CMAKE_INSTALL_BINDIR}\")
  string(REPLACE % %% DOCURL \"\${FDPE_PREFIX}/${CMAKE_INSTALL_DOCDIR}\")
  string(REPLACE \" \" %%20 DOCURL \"\${DOCURL}\")
" COMPONENT fdpe)
foreach(unit fdpe-agent@.service fdpe-datagen.service fdpe-swarm.target fdpe-discovery-server@.service)
  install(CODE "
    configure_file(\"${CMAKE_CURRENT_SOURCE_DIR}/services/systemd/${unit}.in\"
                   \"\$ENV{DESTDIR}\${FDPE_PREFIX}/lib/systemd/system/${unit}\" @ONLY)
    message(STATUS \"Installing: \$ENV{DESTDIR}\${FDPE_PREFIX}/lib/systemd/system/${unit}\")
  " COMPONENT fdpe)
endforeach()
# The CMake package for other projects (src/core/fdpeConfig.cmake.in):
#   fdpe::core     the numerical core, Eigen only (export set fdpeTargets, always loaded)
#   fdpe::sim      the in-process simulator, with fdpe::problem (scenarios, logged data),
#                  fdpe::config (the YAML loader), fdpe::runtime and fdpe::version (export set
#                  fdpeSimTargets, loaded for find_package(fdpe COMPONENTS sim|problem|config|runtime),
#                  which also finds their link dependencies: yaml-cpp, HDF5, OpenSSL, spdlog, ...)
foreach(t core flags version runtime config problem sim)
  set_target_properties(fdpe_${t} PROPERTIES EXPORT_NAME ${t})
endforeach()
install(TARGETS fdpe_core fdpe_flags EXPORT fdpeTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev)
install(TARGETS fdpe_version fdpe_runtime fdpe_config fdpe_problem fdpe_sim EXPORT fdpeSimTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev)
foreach(d core config problem sim runtime)
  install(DIRECTORY include/fdpe/${d} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fdpe COMPONENT dev)
endforeach()
install(FILES include/fdpe/version.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fdpe COMPONENT dev)
install(EXPORT fdpeTargets NAMESPACE fdpe:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fdpe COMPONENT dev)
install(EXPORT fdpeSimTargets NAMESPACE fdpe:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fdpe COMPONENT dev)
configure_package_config_file(src/core/fdpeConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/fdpeConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fdpe)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/fdpeConfigVersion.cmake VERSION ${PROJECT_VERSION}
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/fdpeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/fdpeConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fdpe COMPONENT dev)
include(cmake/packaging.cmake)

if(FDPE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FDPE_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
