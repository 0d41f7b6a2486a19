add_executable(fdpe-agent main.cpp agent_app.cpp)
target_link_libraries(fdpe-agent PRIVATE fdpe_agent fdpe_dds fdpe_security fdpe_problem fdpe_report fdpe_runtime CLI11::CLI11 fdpe_flags)
