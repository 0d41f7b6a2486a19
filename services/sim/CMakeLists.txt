add_executable(fdpe-sim main.cpp sim_app.cpp)
target_link_libraries(fdpe-sim PRIVATE fdpe_sim fdpe_report fdpe_runtime CLI11::CLI11 fdpe_flags)
