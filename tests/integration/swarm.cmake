# Whole-swarm tests: fdpe-swarm, fdpe-agent and fdpe-datagen as real processes over Fast DDS.
add_executable(test_swarm integration/test_swarm.cpp)
target_link_libraries(test_swarm PRIVATE fdpe_sim fdpe_report fdpe_runtime fdpe_version GTest::gtest_main nlohmann_json::nlohmann_json fdpe_flags)
target_compile_definitions(test_swarm PRIVATE
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
  FDPE_CMAKE_VERSION="${PROJECT_VERSION}"
  FDPE_AGENT_BIN="$<TARGET_FILE:fdpe-agent>"
  FDPE_DATAGEN_BIN="$<TARGET_FILE:fdpe-datagen>"
  FDPE_SWARM_BIN="$<TARGET_FILE:fdpe-swarm>"
  FDPE_SIM_BIN="$<TARGET_FILE:fdpe-sim>"
  FDPE_MONITOR_BIN="$<TARGET_FILE:fdpe-monitor>"
  FDPE_VALUE_BIN="$<TARGET_FILE:fdpe-value>")
add_dependencies(test_swarm fdpe-agent fdpe-datagen fdpe-swarm fdpe-sim fdpe-monitor fdpe-value)
gtest_discover_tests(test_swarm TEST_FILTER "-SwarmScale.*")
# gtest_discover_tests flattens list-valued PROPERTIES (LABELS "integration;swarm" became the
# label "integration" plus a bogus property "swarm"), so the labels and the timeout are set by a
# CTest include file that runs after the discovered-tests file.
# The file is configured with the build's timeout (900 s x FDPE_TEST_TIME_SCALE).
math(EXPR FDPE_SWARM_TEST_TIMEOUT "900 * ${FDPE_TEST_TIME_SCALE}")
configure_file(${CMAKE_CURRENT_LIST_DIR}/swarm_labels.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/swarm_labels.cmake @ONLY)
set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_BINARY_DIR}/swarm_labels.cmake)
# The K=100 runs are long on 2 cores (a 20-epoch reliable run, then 200 epochs of the paper's
# network with lockstep): label them so CI (ctest -LE long) skips them; `make test-long` runs them.
add_test(NAME SwarmScale.HundredAgentProcesses COMMAND test_swarm --gtest_filter=SwarmScale.*)
set_tests_properties(SwarmScale.HundredAgentProcesses PROPERTIES LABELS "long;swarm" TIMEOUT 7200)

# Durable agents: kills, restarts, freezes, damaged checkpoints, and a foreign participant.
add_executable(fdpe-test-foreign integration/foreign_peer.cpp)
target_include_directories(fdpe-test-foreign PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
target_link_libraries(fdpe-test-foreign PRIVATE fdpe_dds fdpe_idl fastrtps fastcdr fdpe_runtime CLI11::CLI11 fdpe_flags)
# A test program that runs the services (and fdpe-test-foreign) as real processes: one ctest
# test per TEST() with `labels` and `timeout`.
function(fdpe_process_test name labels timeout)
  add_executable(${name} integration/${name}.cpp)
  target_link_libraries(${name} PRIVATE fdpe_sim fdpe_report fdpe_runtime GTest::gtest_main nlohmann_json::nlohmann_json
                        fdpe_flags)
  target_compile_definitions(${name} PRIVATE
    FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
    FDPE_AGENT_BIN="$<TARGET_FILE:fdpe-agent>"
    FDPE_DATAGEN_BIN="$<TARGET_FILE:fdpe-datagen>"
    FDPE_SWARM_BIN="$<TARGET_FILE:fdpe-swarm>"
    FDPE_FOREIGN_BIN="$<TARGET_FILE:fdpe-test-foreign>")
  add_dependencies(${name} fdpe-agent fdpe-datagen fdpe-swarm fdpe-test-foreign)
  gtest_add_tests(TARGET ${name} TEST_LIST tests)
  set_tests_properties(${tests} PROPERTIES LABELS "${labels}" TIMEOUT ${timeout})
endfunction()
fdpe_process_test(test_durable "integration;swarm;durable" 900)

# sd_notify: READY, WATCHDOG, STATUS and STOPPING against a notification socket of the test's own.
add_executable(test_notify integration/test_notify.cpp)
target_link_libraries(test_notify PRIVATE fdpe_sim fdpe_report fdpe_runtime GTest::gtest_main fdpe_flags)
target_compile_definitions(test_notify PRIVATE
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
  FDPE_AGENT_BIN="$<TARGET_FILE:fdpe-agent>"
  FDPE_DATAGEN_BIN="$<TARGET_FILE:fdpe-datagen>")
add_dependencies(test_notify fdpe-agent fdpe-datagen)
gtest_add_tests(TARGET test_notify TEST_LIST notify_tests)
set_tests_properties(${notify_tests} PROPERTIES LABELS "integration;notify" TIMEOUT 600)

# Swarms over network namespaces (fdpe-swarm up --hosts): hosts, Discovery Server without
# multicast, packet loss. Needs root; each test creates and removes its own namespaces.
add_executable(test_hosts integration/test_hosts.cpp)
target_link_libraries(test_hosts PRIVATE fdpe_sim fdpe_report fdpe_runtime GTest::gtest_main nlohmann_json::nlohmann_json fdpe_flags)
target_compile_definitions(test_hosts PRIVATE
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
  FDPE_AGENT_BIN="$<TARGET_FILE:fdpe-agent>"
  FDPE_SWARM_BIN="$<TARGET_FILE:fdpe-swarm>")
add_dependencies(test_hosts fdpe-agent fdpe-datagen fdpe-swarm)
gtest_add_tests(TARGET test_hosts TEST_LIST hosts_tests)
set_tests_properties(${hosts_tests} PROPERTIES LABELS "integration;hosts" TIMEOUT 900)
# The secure ones also carry the security label (ctest -L security).
foreach(t IN LISTS hosts_tests)
  if(t MATCHES "^SecureHosts\\.")
    set_tests_properties(${t} PROPERTIES LABELS "integration;hosts;security")
  endif()
endforeach()
add_executable(test_netlab integration/test_netlab.cpp)
target_link_libraries(test_netlab PRIVATE fdpe_netlab fdpe_runtime GTest::gtest_main fdpe_flags)
gtest_add_tests(TARGET test_netlab TEST_LIST netlab_tests)
set_tests_properties(${netlab_tests} PROPERTIES LABELS "integration;hosts" TIMEOUT 300)

# DDS-Security: certificates from `fdpe-swarm certs`, a secure swarm, outsiders and a compromised
# agent (fdpe-test-foreign with agent 3's credentials), refused credentials.
fdpe_process_test(test_security "integration;swarm;security" 1800)

# scenario.kind dataset as users meet it: fleets of logs written by scripts/fleet_logs.py (h5py,
# CSV), swarms and fdpe-sim with the same bits, the files' theta recomputed outside
# (scripts/check_dataset_theta.py), the stopping rule through a kill, bad logs, edited logs.
set(FDPE_PYTHON3 /usr/bin/python3 CACHE FILEPATH "Debian's python3, with python3-numpy and python3-h5py (the dataset tests)")
fdpe_process_test(test_datasets "integration;swarm;datasets" 900)
target_compile_definitions(test_datasets PRIVATE
  FDPE_SIM_BIN="$<TARGET_FILE:fdpe-sim>"
  FDPE_VALUE_BIN="$<TARGET_FILE:fdpe-value>"
  FDPE_PYTHON3="${FDPE_PYTHON3}"
  FDPE_SCRIPTS_DIR="${FDPE_SOURCE_DIR}/scripts")
add_dependencies(test_datasets fdpe-sim fdpe-value)
