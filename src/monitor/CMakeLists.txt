# fdpe_monitor: log-based monitoring of a swarm (fdpe-monitor): the log-line model, its
# renderers (table, JSON, plain lines), the file/folder/stdin follower and the plot extraction.
# No DDS: the --dds mode of fdpe-monitor translates the status topic into the model's updates.
add_library(fdpe_monitor STATIC
  model.cpp
  render.cpp
  follower.cpp
  plot.cpp
)
add_library(fdpe::monitor ALIAS fdpe_monitor)
target_include_directories(fdpe_monitor PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_monitor
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE fdpe_runtime fdpe_flags)  # fdpe_runtime: Subprocess runs gnuplot
