# Fast DDS tests and the ping-pong benchmark. Included from tests/CMakeLists.txt when
# FDPE_BUILD_DDS is ON. Every DDS test locks a domain of its own (fdpe::test::unique_domain in
# support/process.hpp), so parallel ctest runs never see each other; none of them sleeps to synchronise. Tests are registered with
# gtest_add_tests (source scan at configure time): gtest_discover_tests in CMake 3.25 writes a
# multi-label LABELS property unquoted, so only the first label would stick.
find_package(Threads REQUIRED)
set(FDPE_DDS_PROFILES_XML ${FDPE_SOURCE_DIR}/config/dds/fdpe-profiles.xml)

# In-process tests of the topics, of the exchange over the wire and of the wire type. They reach into src/dds
# (internal QoS catalogue) and write malformed samples with the generated types, hence fdpe_idl.
add_executable(test_dds_topics integration/dds_topics.cpp)
target_include_directories(test_dds_topics PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
target_link_libraries(test_dds_topics PRIVATE fdpe_dds fdpe_idl fastrtps fastcdr GTest::gtest_main Threads::Threads
                      fdpe_flags)
target_compile_definitions(test_dds_topics PRIVATE FDPE_DDS_PROFILES="${FDPE_DDS_PROFILES_XML}")
gtest_add_tests(TARGET test_dds_topics TEST_LIST dds_topics_tests)
set_tests_properties(${dds_topics_tests} PROPERTIES LABELS "integration;dds" TIMEOUT 180)

# config/dds/fdpe-profiles.xml == built-in QoS; profile loading errors.
add_executable(test_dds_profiles integration/dds_profiles.cpp)
target_include_directories(test_dds_profiles PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
target_link_libraries(test_dds_profiles PRIVATE fdpe_dds fdpe_idl fastrtps fastcdr GTest::gtest_main fdpe_flags)
target_compile_definitions(test_dds_profiles PRIVATE FDPE_DDS_PROFILES="${FDPE_DDS_PROFILES_XML}")
gtest_add_tests(TARGET test_dds_profiles TEST_LIST dds_profiles_tests)
set_tests_properties(${dds_profiles_tests} PROPERTIES LABELS "integration;dds" TIMEOUT 120)

# Latency benchmark: the exchange's round trip, a bare Fast DDS round trip of the same message,
# and the K=2 round pattern (scripts/bench.py and scripts/bench-pingpong.sh run it). Built with
# the tests; it does not depend on Google Benchmark. The raw path uses the generated type
# directly, hence fdpe_idl.
add_executable(fdpe-dds-pingpong bench/dds_pingpong.cpp bench/dds_raw_pingpong.cpp)
target_link_libraries(fdpe-dds-pingpong PRIVATE fdpe_dds fdpe_idl fastrtps fastcdr CLI11::CLI11
                      nlohmann_json::nlohmann_json Threads::Threads fdpe_flags)
target_compile_definitions(fdpe-dds-pingpong PRIVATE FDPE_DDS_PROFILES="${FDPE_DDS_PROFILES_XML}")
# Each path once, briefly, cross-process: the benchmark itself must keep working (no timing is
# asserted; the figures come from scripts/bench.py).
foreach(path exchange raw symmetric raw-symmetric)
  add_test(NAME DdsPingPong.${path}
           COMMAND fdpe-dds-pingpong --path ${path} --samples 200 --warmup 20)
  set_tests_properties(DdsPingPong.${path} PROPERTIES LABELS "integration;dds;bench" TIMEOUT 120
                       PASS_REGULAR_EXPRESSION "\"path\":\"${path}\".*\"samples\":200")
endforeach()
