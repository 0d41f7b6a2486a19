# Unit tests of the YAML configuration layer (fdpe_config).
add_executable(test_config ${CMAKE_CURRENT_LIST_DIR}/test_config.cpp)
target_link_libraries(test_config PRIVATE fdpe_config GTest::gtest_main fdpe_flags)
target_compile_definitions(test_config PRIVATE
  FDPE_TEST_DATA_DIR="${FDPE_SOURCE_DIR}/tests/data"
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config")
gtest_discover_tests(test_config PROPERTIES LABELS unit)
