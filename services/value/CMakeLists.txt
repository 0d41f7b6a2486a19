add_executable(fdpe-value main.cpp)
target_link_libraries(fdpe-value PRIVATE fdpe_report fdpe_problem fdpe_runtime CLI11::CLI11 fdpe_flags)
