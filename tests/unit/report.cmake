# Unit tests of fdpe_report: CSV/JSON round trips, the dataset export, Figure 1 and the
# independent theta_emp check (scripts/check_theta_emp.py, run through FDPE_TEST_PYTHON3).
add_executable(test_report unit/test_report.cpp)
target_link_libraries(test_report PRIVATE fdpe_report fdpe_sim GTest::gtest_main fdpe_flags)
target_compile_definitions(test_report PRIVATE
  FDPE_TEST_PYTHON3="${FDPE_TEST_PYTHON3}"
  FDPE_CHECK_THETA_EMP_SCRIPT="${FDPE_SOURCE_DIR}/scripts/check_theta_emp.py"
  FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config")
gtest_discover_tests(test_report PROPERTIES LABELS unit)
