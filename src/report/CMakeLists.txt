# fdpe_report: the results folder (curves, final iterates, summary, dataset export, Figure 1).
add_library(fdpe_report STATIC
  io.cpp
  report.cpp
  dataset.cpp
  figure.cpp
  alone.cpp
  gnuplot_script.cpp
  agent_results.cpp
  value_file.cpp
)
add_library(fdpe::report ALIAS fdpe_report)
target_include_directories(fdpe_report PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_report
  PUBLIC fdpe_problem fdpe_version nlohmann_json::nlohmann_json
  PRIVATE fdpe_runtime fdpe_flags)  # fdpe_runtime: Subprocess runs gnuplot; durable writes
