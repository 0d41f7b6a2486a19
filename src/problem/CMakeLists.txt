# fdpe_problem: what a run solves, from a Config: the network, the scenarios and their data, the
# algorithm factory and the results model. The simulator, the agent, the data generator and the
# report all use it; it needs neither the simulator nor DDS.
add_library(fdpe_problem STATIC
  scenario.cpp
  results.cpp
  dataset.cpp
  csv_log.cpp
  hdf5_log.cpp
)
add_library(fdpe::problem ALIAS fdpe_problem)
target_include_directories(fdpe_problem PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_problem PUBLIC fdpe_core fdpe_config PRIVATE fdpe_runtime hdf5::hdf5 OpenSSL::Crypto fdpe_flags)
