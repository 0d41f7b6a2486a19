find_package(GTest REQUIRED)
include(GoogleTest)
# The default of fdpe::test::time_scale() (tests/support/process.hpp) in this build.
add_compile_definitions(FDPE_TEST_TIME_SCALE_DEFAULT=${FDPE_TEST_TIME_SCALE})

# The Python interpreter of the tests that run scripts/ (report's theta_emp check, the docs' figures).
find_package(Python3 COMPONENTS Interpreter QUIET)
if(Python3_Interpreter_FOUND)
  set(FDPE_TEST_PYTHON3 ${Python3_EXECUTABLE})
else()
  set(FDPE_TEST_PYTHON3 python3)
endif()

# Unit tests are grouped by area; each area file adds its own executables and tests.
include(unit/core.cmake)
include(unit/config.cmake OPTIONAL)
include(unit/report.cmake OPTIONAL)
include(unit/sim.cmake OPTIONAL)
include(unit/faults.cmake OPTIONAL)
include(unit/runtime.cmake OPTIONAL)
include(unit/checkpoint.cmake OPTIONAL)
include(unit/driver.cmake OPTIONAL)
include(unit/deploy.cmake)
include(unit/monitor.cmake)
include(unit/docs.cmake)
if(FDPE_BUILD_DDS)
  include(unit/wire.cmake)
  include(integration/dds.cmake OPTIONAL)
  include(integration/swarm.cmake)
  include(deploy/deploy.cmake)
  include(deploy/live.cmake)
endif()
if(FDPE_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# Slower builds (sanitizers, FDPE_TEST_TIME_SCALE in the top-level CMakeLists.txt): every TIMEOUT
# set above is multiplied here, in one place. The discovered swarm tests get theirs from
# swarm_labels.cmake, which is configured with the same factor.
if(NOT FDPE_TEST_TIME_SCALE EQUAL 1)
  get_property(fdpe_all_tests DIRECTORY PROPERTY TESTS)
  foreach(t IN LISTS fdpe_all_tests)
    get_test_property(${t} TIMEOUT fdpe_timeout)
    if(fdpe_timeout)
      math(EXPR fdpe_timeout "${fdpe_timeout} * ${FDPE_TEST_TIME_SCALE}")
      set_tests_properties(${t} PROPERTIES TIMEOUT ${fdpe_timeout})
    endif()
  endforeach()
endif()

# Build groups for the Makefile's sanitizer targets (docs/sanitizers.md). One target each, so
# that `cmake --build --target` builds all of it in parallel (a list of targets is built one
# after the other): the unit tests plus test_swarm for `make test-asan-ci`, and the DDS, swarm
# and durable tests for `make test-tsan`.
add_custom_target(fdpe_unit_and_swarm_tests)
add_dependencies(fdpe_unit_and_swarm_tests test_core test_finite_mdp test_step_rule test_dataset test_config test_report test_sim test_faults
                 test_runtime test_supervisor test_allocator test_checkpoint test_driver test_deploy test_monitor)
if(FDPE_BUILD_DDS)
  add_dependencies(fdpe_unit_and_swarm_tests test_swarm)
  add_custom_target(fdpe_dds_and_swarm_tests)
  add_dependencies(fdpe_dds_and_swarm_tests test_dds_topics test_dds_profiles fdpe-dds-pingpong test_swarm
                   test_durable test_security)
endif()
