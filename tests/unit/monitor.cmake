# Unit tests of fdpe_monitor (the log-line model, renderers, follower, plot data): no processes.
add_executable(test_monitor ${CMAKE_CURRENT_LIST_DIR}/test_monitor.cpp)
target_link_libraries(test_monitor PRIVATE fdpe_monitor fdpe_runtime GTest::gtest_main nlohmann_json::nlohmann_json fdpe_flags)
gtest_add_tests(TARGET test_monitor TEST_PREFIX "monitor." TEST_LIST monitor_tests)  # ctest -R monitor
set_tests_properties(${monitor_tests} PROPERTIES LABELS unit TIMEOUT 120)

# fdpe-monitor as a process (label integration): on a real swarm's logs with a kill -9 and a
# restart, on a live swarm (growing logs and the DDS status topic), following files, exit
# codes and plot. Each swarm takes a flock-locked DDS domain of its own (support/process.hpp).
if(FDPE_BUILD_DDS)
  add_executable(test_monitor_live ${CMAKE_CURRENT_LIST_DIR}/test_monitor_live.cpp)
  target_link_libraries(test_monitor_live PRIVATE fdpe_sim fdpe_report fdpe_config fdpe_runtime GTest::gtest_main
                        nlohmann_json::nlohmann_json fdpe_flags)
  target_compile_definitions(test_monitor_live PRIVATE
    FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
    FDPE_MONITOR_BIN="$<TARGET_FILE:fdpe-monitor>"
    FDPE_SWARM_BIN="$<TARGET_FILE:fdpe-swarm>")
  add_dependencies(test_monitor_live fdpe-monitor fdpe-swarm fdpe-agent fdpe-datagen)
  gtest_add_tests(TARGET test_monitor_live TEST_PREFIX "monitor." TEST_LIST monitor_live_tests)
  set_tests_properties(${monitor_live_tests} PROPERTIES LABELS integration TIMEOUT 900)
endif()
