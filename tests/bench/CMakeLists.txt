find_package(benchmark REQUIRED)
add_executable(bench_sim bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE fdpe_sim fdpe_config benchmark::benchmark fdpe_flags)
