# fdpe_version: fdpe::version() and fdpe::commit() (include/fdpe/version.hpp). The commit is
# read at every build, not only when CMake configures, so a binary never names a stale one.
set(FDPE_BUILD_INFO ${CMAKE_CURRENT_BINARY_DIR}/build_info.cpp)
add_custom_target(fdpe_build_info
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${FDPE_SOURCE_DIR} -DVERSION=${PROJECT_VERSION} -DOUT=${FDPE_BUILD_INFO}
          -P ${FDPE_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${FDPE_BUILD_INFO}
  COMMENT "Reading the git commit for fdpe --version"
  VERBATIM)
add_library(fdpe_version STATIC ${FDPE_BUILD_INFO})
add_library(fdpe::version ALIAS fdpe_version)
add_dependencies(fdpe_version fdpe_build_info)
target_include_directories(fdpe_version PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_version PRIVATE fdpe_flags)
