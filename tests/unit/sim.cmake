add_executable(test_sim unit/test_sim.cpp)
target_link_libraries(test_sim PRIVATE fdpe_sim fdpe_runtime GTest::gtest_main OpenSSL::Crypto fdpe_flags)
target_compile_definitions(test_sim PRIVATE FDPE_CONFIG_DIR="${FDPE_SOURCE_DIR}/config"
                                            FDPE_SIM_BIN="$<TARGET_FILE:fdpe-sim>"
                                            FDPE_PRESET_BITS_FILE="${FDPE_SOURCE_DIR}/tests/data/preset-final-theta.sha256")
add_dependencies(test_sim fdpe-sim)
gtest_discover_tests(test_sim PROPERTIES LABELS unit)
