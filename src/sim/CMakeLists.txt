# fdpe_sim: the in-process network simulator (K runners against a perfect lockstep exchange).
add_library(fdpe_sim STATIC
  simulator.cpp
)
add_library(fdpe::sim ALIAS fdpe_sim)
target_include_directories(fdpe_sim PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_sim PUBLIC fdpe_problem PRIVATE fdpe_flags)
