# Unit tests of the per-agent driver and what surrounds it: stop token, round schedule, round
# buffer, AgentRunner (with a small in-test exchange), the simulator as K runners, the agent
# checkpoint payload and the agent results file.
add_executable(test_driver unit/test_driver.cpp)
target_link_libraries(test_driver PRIVATE fdpe_sim fdpe_net fdpe_agent fdpe_report fdpe_config fdpe_core
                                          GTest::gtest_main fdpe_flags)
target_compile_definitions(test_driver PRIVATE FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config")
gtest_add_tests(TARGET test_driver SOURCES unit/test_driver.cpp TEST_LIST fdpe_driver_tests)
set_tests_properties(${fdpe_driver_tests} PROPERTIES LABELS unit)
