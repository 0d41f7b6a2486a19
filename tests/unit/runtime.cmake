# Unit tests of fdpe_runtime: Subprocess (exit codes, deadlines, stop escalation, redirections,
# environment, signal reset). Registered with gtest_add_tests like integration/dds.cmake.
add_executable(test_runtime unit/test_runtime.cpp)
target_link_libraries(test_runtime PRIVATE fdpe_runtime GTest::gtest_main fdpe_flags)
gtest_add_tests(TARGET test_runtime TEST_LIST runtime_tests)
set_tests_properties(${runtime_tests} PROPERTIES LABELS unit TIMEOUT 120)
