# fdpe_sim: scenario construction and the in-process network simulator.
add_library(fdpe_sim STATIC
  scenario.cpp
  simulator.cpp
)
add_library(fdpe::sim ALIAS fdpe_sim)
target_include_directories(fdpe_sim PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_sim PUBLIC fdpe_core fdpe_config PRIVATE fdpe_flags)
