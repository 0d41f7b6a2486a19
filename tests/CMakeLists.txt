find_package(GTest REQUIRED)
include(GoogleTest)

# Unit tests are grouped by area; each area file adds its own executables and tests.
include(unit/core.cmake)
include(unit/config.cmake OPTIONAL)
include(unit/report.cmake OPTIONAL)
include(unit/sim.cmake OPTIONAL)
if(FDPE_BUILD_DDS)
  include(integration/dds.cmake OPTIONAL)
endif()
if(FDPE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
