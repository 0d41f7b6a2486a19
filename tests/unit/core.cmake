add_executable(test_core unit/test_core.cpp)
target_link_libraries(test_core PRIVATE fdpe_core GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_core PROPERTIES LABELS unit)

add_executable(test_finite_mdp unit/test_finite_mdp.cpp)
target_link_libraries(test_finite_mdp PRIVATE fdpe_core GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_finite_mdp PROPERTIES LABELS unit)
