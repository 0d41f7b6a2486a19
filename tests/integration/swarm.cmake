# Whole-swarm tests: fdpe-swarm, fdpe-agent and fdpe-datagen as real processes over Fast DDS.
add_executable(test_swarm integration/test_swarm.cpp)
target_link_libraries(test_swarm PRIVATE fdpe_sim fdpe_report fdpe_runtime GTest::gtest_main nlohmann_json::nlohmann_json fdpe_flags)
target_compile_definitions(test_swarm PRIVATE
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
  FDPE_AGENT_BIN="$<TARGET_FILE:fdpe-agent>"
  FDPE_DATAGEN_BIN="$<TARGET_FILE:fdpe-datagen>"
  FDPE_SWARM_BIN="$<TARGET_FILE:fdpe-swarm>")
add_dependencies(test_swarm fdpe-agent fdpe-datagen fdpe-swarm)
gtest_discover_tests(test_swarm TEST_FILTER "-SwarmScale.*")
# gtest_discover_tests flattens list-valued PROPERTIES (LABELS "integration;swarm" became the
# label "integration" plus a bogus property "swarm"), so the labels and the timeout are set by a
# CTest include file that runs after the discovered-tests file.
set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_LIST_DIR}/swarm_labels.cmake)
# The K=100 run is long on 2 cores: label it so CI (ctest -LE long) skips it; `make test-long` runs it.
add_test(NAME SwarmScale.HundredAgentProcesses COMMAND test_swarm --gtest_filter=SwarmScale.*)
set_tests_properties(SwarmScale.HundredAgentProcesses PROPERTIES LABELS "long;swarm" TIMEOUT 3600)
