# Unit tests of fdpe_runtime: Subprocess (exit codes, deadlines, stop escalation, redirections,
# environment, signal reset). Registered with gtest_add_tests like integration/dds.cmake.
add_executable(test_runtime unit/test_runtime.cpp)
target_link_libraries(test_runtime PRIVATE fdpe_runtime GTest::gtest_main fdpe_flags)
gtest_add_tests(TARGET test_runtime TEST_LIST runtime_tests)
set_tests_properties(${runtime_tests} PROPERTIES LABELS unit TIMEOUT 120)

# runtime::keep_freed_memory (a process of its own: it changes the allocator's thresholds).
add_executable(test_allocator unit/test_allocator.cpp)
target_link_libraries(test_allocator PRIVATE fdpe_runtime GTest::gtest_main fdpe_flags)
gtest_add_tests(TARGET test_allocator TEST_LIST allocator_tests)
set_tests_properties(${allocator_tests} PROPERTIES LABELS unit TIMEOUT 60)

# runtime::Supervisor: restarts, permanent codes, the SIGTERM -> SIGKILL escalation, signals,
# sidecars and observers, with real child processes.
add_executable(test_supervisor unit/test_supervisor.cpp)
target_link_libraries(test_supervisor PRIVATE fdpe_runtime GTest::gtest_main fdpe_flags)
gtest_add_tests(TARGET test_supervisor TEST_LIST supervisor_tests)
set_tests_properties(${supervisor_tests} PROPERTIES LABELS unit TIMEOUT 120)
