cmake_minimum_required(VERSION 3.25)
project(fdpe VERSION 0.1.0 LANGUAGES CXX)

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

# One set of flags for every FDPE target: bit-identical results between the simulator and the
# DDS swarm need identical floating-point code, so no -ffast-math and no FMA contraction.
add_library(fdpe_flags INTERFACE)
target_compile_options(fdpe_flags INTERFACE -Wall -Wextra -Wpedantic -ffp-contract=off -fno-fast-math)
if(FDPE_WERROR)
  target_compile_options(fdpe_flags INTERFACE -Werror)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(OpenSSL REQUIRED)

set(FDPE_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(src/core)
add_subdirectory(src/config)
add_subdirectory(src/sim)
add_subdirectory(src/report)
add_subdirectory(src/runtime)
if(FDPE_BUILD_DDS)
  find_package(fastcdr REQUIRED)
  find_package(fastrtps REQUIRED)
  add_subdirectory(idl)
  add_subdirectory(src/dds)
endif()
add_subdirectory(services)

if(FDPE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
