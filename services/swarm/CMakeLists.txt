add_executable(fdpe-swarm main.cpp swarm_app.cpp swarm_observers.cpp results.cpp)
target_link_libraries(fdpe-swarm PRIVATE fdpe_agent fdpe_deploy fdpe_netlab fdpe_dds fdpe_security fdpe_sim fdpe_report fdpe_runtime CLI11::CLI11 fdpe_flags)
# The launcher starts its siblings: build them with it.
add_dependencies(fdpe-swarm fdpe-agent fdpe-datagen)
