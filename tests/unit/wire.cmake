# Unit tests of the receiving side of the wire types (src/dds/wire.hpp): the generated type
# support behind fdpe_dds's guard and the from_wire conversions, on bytes in memory (no DDS
# participant, no network). Included from tests/CMakeLists.txt when FDPE_BUILD_DDS is ON; they
# reach into src/dds and build samples with the generated types, hence fdpe_idl.
add_executable(test_wire ${CMAKE_CURRENT_LIST_DIR}/test_wire.cpp)
target_include_directories(test_wire PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
target_link_libraries(test_wire PRIVATE fdpe_dds fdpe_idl fastrtps fastcdr GTest::gtest_main fdpe_flags)
gtest_discover_tests(test_wire PROPERTIES LABELS unit)
