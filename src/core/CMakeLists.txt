# fdpe_core: the pure numerical core. Links Eigen and nothing else.
add_library(fdpe_core STATIC
  rng.cpp
  topology.cpp
  problem.cpp
  auv_lqr.cpp
  features.cpp
  importance.cpp
  logged.cpp
  finite_mdp.cpp
  algorithm.cpp
  stop.cpp
  runner.cpp
  step_rule.cpp
)
add_library(fdpe::core ALIAS fdpe_core)
target_include_directories(fdpe_core PUBLIC
  $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(fdpe_core PUBLIC Eigen3::Eigen PRIVATE fdpe_flags)
target_compile_features(fdpe_core PUBLIC cxx_std_17)
set_target_properties(fdpe_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
