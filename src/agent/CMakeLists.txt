# fdpe_agent: what an agent daemon keeps and reports besides the maths: its state directory
# (checkpoints, dataset copy, start count), the checkpoint payload, and the observers that turn
# an AgentRunner's progress into results, JSON logs, DDS status and checkpoints.
add_library(fdpe_agent STATIC
  checkpoint.cpp
  journal.cpp
  state.cpp
  observers.cpp
)
add_library(fdpe::agent ALIAS fdpe_agent)
target_include_directories(fdpe_agent PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_agent
  PUBLIC fdpe_core fdpe_net fdpe_report fdpe_runtime fdpe_config
  PRIVATE OpenSSL::Crypto fdpe_flags)
