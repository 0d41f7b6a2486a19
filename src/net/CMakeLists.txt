# fdpe_net: the agent-to-agent protocol, independent of the transport (round buffer, handshake,
# re-requests, rejoin, replay checks, barriers) and an in-memory fault-injecting network for
# tests. fdpe_dds carries the same protocol over Fast DDS.
add_library(fdpe_net STATIC
  round_buffer.cpp
  protocol.cpp
  memory_network.cpp
)
add_library(fdpe::net ALIAS fdpe_net)
target_include_directories(fdpe_net PUBLIC
  $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_net PUBLIC fdpe_core fdpe_runtime PRIVATE fdpe_flags)
set_target_properties(fdpe_net PROPERTIES POSITION_INDEPENDENT_CODE ON)
