add_executable(fdpe-monitor main.cpp monitor_app.cpp)
target_link_libraries(fdpe-monitor PRIVATE fdpe_monitor fdpe_dds fdpe_security fdpe_config fdpe_runtime fdpe_core CLI11::CLI11 fdpe_flags)
