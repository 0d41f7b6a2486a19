# libFuzzer fuzzers of every reader that takes bytes from outside (docs/fuzzing.md), built when
# FDPE_BUILD_FUZZERS is ON (top-level CMakeLists.txt adds the coverage and sanitizer flags to
# every target of such a build). `make fuzz` / `make fuzz-smoke` build the target fdpe_fuzzers
# and run each fuzzer on a copy of its corpus in tests/fuzz/corpus/<name>/.
if(NOT FDPE_BUILD_DDS)
  message(FATAL_ERROR "FDPE_BUILD_FUZZERS needs FDPE_BUILD_DDS=ON (fuzz_wire decodes the IDL types)")
endif()

add_custom_target(fdpe_fuzzers)

# fdpe_add_fuzzer(<name> LIBS <libraries...>): the executable fuzz_<name> from fuzz_<name>.cpp.
function(fdpe_add_fuzzer name)
  cmake_parse_arguments(F "" "" "LIBS" ${ARGN})
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE ${F_LIBS} fdpe_flags)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  add_dependencies(fdpe_fuzzers fuzz_${name})
endfunction()

# The receiving side of the wire types is internal to fdpe_dds (src/dds/wire.hpp), and the
# generated IDL types are its private dependency: the wire fuzzer includes both, as the DDS
# tests do.
fdpe_add_fuzzer(config LIBS fdpe_config)
fdpe_add_fuzzer(wire LIBS fdpe_dds fdpe_idl fdpe_agent fdpe_net fastcdr fastrtps)
target_include_directories(fuzz_wire PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
fdpe_add_fuzzer(checkpoint LIBS fdpe_agent fdpe_net)
fdpe_add_fuzzer(checkpoint_file LIBS fdpe_agent fdpe_runtime)
fdpe_add_fuzzer(journal LIBS fdpe_agent fdpe_runtime)
fdpe_add_fuzzer(csv_log LIBS fdpe_problem fdpe_runtime fdpe_core fdpe_config)

# fuzz_seed_gen writes the seed corpora (samples, checkpoints, a journal, CSV logs) into
# tests/fuzz/corpus; tests/fuzz/make_corpus.sh runs it. Not a fuzzer: it has its own main.
add_executable(fuzz_seed_gen fuzz_seed_gen.cpp)
target_link_libraries(fuzz_seed_gen PRIVATE fdpe_sim fdpe_agent fdpe_dds fdpe_idl fdpe_net fdpe_config
                                            fastcdr fastrtps fdpe_flags)
target_include_directories(fuzz_seed_gen PRIVATE ${FDPE_SOURCE_DIR}/src/dds)
add_dependencies(fdpe_fuzzers fuzz_seed_gen)
