# Unit tests of the checkpoint storage layer (fdpe_runtime: durable_file, checkpoint_store,
# state_dir), including SIGKILL in the middle of a save through the test-only fault hook.
add_executable(checkpoint_crash_helper unit/checkpoint_crash_helper.cpp)
target_link_libraries(checkpoint_crash_helper PRIVATE fdpe_runtime fdpe_flags)

add_executable(test_checkpoint unit/test_checkpoint.cpp)
# OpenSSL only to check the documented file format independently of the store's own code.
target_link_libraries(test_checkpoint PRIVATE fdpe_runtime OpenSSL::Crypto GTest::gtest_main fdpe_flags)
target_compile_definitions(test_checkpoint PRIVATE
  FDPE_CHECKPOINT_CRASH_HELPER="$<TARGET_FILE:checkpoint_crash_helper>")
add_dependencies(test_checkpoint checkpoint_crash_helper)
gtest_add_tests(TARGET test_checkpoint SOURCES unit/test_checkpoint.cpp TEST_LIST fdpe_checkpoint_tests)
set_tests_properties(${fdpe_checkpoint_tests} PROPERTIES LABELS unit)
