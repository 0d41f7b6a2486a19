# fdpe_deploy: systemd and docker-compose files generated from a swarm's config (text only).
add_library(fdpe_deploy STATIC deploy.cpp)
target_include_directories(fdpe_deploy PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_deploy PUBLIC fdpe_config PRIVATE fdpe_flags)
