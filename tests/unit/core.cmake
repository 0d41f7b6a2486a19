add_executable(test_core unit/test_core.cpp)
target_link_libraries(test_core PRIVATE fdpe_core GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_core PROPERTIES LABELS unit)

add_executable(test_finite_mdp unit/test_finite_mdp.cpp)
target_link_libraries(test_finite_mdp PRIVATE fdpe_core GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_finite_mdp PROPERTIES LABELS unit)
add_executable(test_step_rule unit/test_step_rule.cpp)
target_link_libraries(test_step_rule PRIVATE fdpe_core GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_step_rule PROPERTIES LABELS unit)

# scenario.kind dataset: features, importance weights, episode ends, the CSV and HDF5 readers,
# ragged minibatches and the round trip of fdpe-sim's export (tests/unit/test_dataset.cpp).
add_executable(test_dataset unit/test_dataset.cpp)
target_link_libraries(test_dataset PRIVATE fdpe_problem fdpe_sim fdpe_report hdf5::hdf5 GTest::gtest_main fdpe_flags)
target_compile_definitions(test_dataset PRIVATE FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config")
gtest_discover_tests(test_dataset PROPERTIES LABELS unit)
