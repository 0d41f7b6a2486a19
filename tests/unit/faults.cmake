# The rejoin protocol under injected faults (net::MemoryNetwork), in one process, injected time.
add_executable(test_faults unit/test_faults.cpp)
target_link_libraries(test_faults PRIVATE fdpe_sim fdpe_net fdpe_runtime GTest::gtest_main fdpe_flags)
target_compile_definitions(test_faults PRIVATE FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config")
gtest_discover_tests(test_faults PROPERTIES LABELS unit)
