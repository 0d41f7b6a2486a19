# Unit tests of the deployment generators (fdpe_deploy) and of the shipped systemd units' timeouts.
add_executable(test_deploy ${CMAKE_CURRENT_LIST_DIR}/test_deploy.cpp)
target_link_libraries(test_deploy PRIVATE fdpe_deploy fdpe_config yaml-cpp GTest::gtest_main fdpe_flags)
target_compile_definitions(test_deploy PRIVATE
  FDPE_SOURCE_DIR="${FDPE_SOURCE_DIR}")
gtest_discover_tests(test_deploy PROPERTIES LABELS unit)
