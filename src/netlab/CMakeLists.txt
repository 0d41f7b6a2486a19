# fdpe_netlab: network namespaces as hosts, with nftables packet loss (fdpe-swarm up --hosts).
add_library(fdpe_netlab STATIC netlab.cpp)
target_include_directories(fdpe_netlab PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_netlab PUBLIC fdpe_runtime PRIVATE fdpe_flags)
