find_package(benchmark REQUIRED)
add_executable(bench_sim bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE fdpe_sim fdpe_config benchmark::benchmark fdpe_flags)
add_executable(bench_checkpoint bench_checkpoint.cpp)
target_link_libraries(bench_checkpoint PRIVATE fdpe_agent fdpe_runtime benchmark::benchmark fdpe_flags)
# The auto-step benchmark (not CI): scripts/bench_steps.py runs it over the declared grid.
add_executable(bench_steps bench_steps.cpp)
target_link_libraries(bench_steps PRIVATE fdpe_sim fdpe_config nlohmann_json::nlohmann_json CLI11::CLI11 fdpe_flags)
# Loading a robot's log (make bench-load, docs/benchmarks.md): 10^6 transitions from CSV and HDF5.
add_executable(bench_load bench_load.cpp)
target_link_libraries(bench_load PRIVATE fdpe_problem fdpe_config hdf5::hdf5 nlohmann_json::nlohmann_json CLI11::CLI11 fdpe_flags)
