# fdpe_dds: the Fast DDS transport (participants, QoS, topics, neighbour exchange, trajectory,
# status and reference I/O). Public headers (include/fdpe/dds) expose no Fast DDS or generated
# type; only this library links fdpe_idl.
add_library(fdpe_dds STATIC
  common.cpp
  qos.cpp
  participant.cpp
  exchange.cpp
  trajectory.cpp
  status.cpp
  reference.cpp
  wire.cpp
)
add_library(fdpe::dds ALIAS fdpe_dds)
target_include_directories(fdpe_dds PUBLIC
  $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_dds
  PUBLIC fdpe_core fdpe_net fdpe_runtime
  PRIVATE fdpe_idl fastrtps fastcdr fdpe_security fdpe_flags)
# fdpe_dds reads only fdpe/config/dds_config.hpp (DdsConfig and the wire bounds, a header of
# plain structs): it does not link the config loader. fdpe_security (credentials) does.
set_target_properties(fdpe_dds PROPERTIES POSITION_INDEPENDENT_CODE ON)
