# Thin mains. Each subdirectory builds one executable.
foreach(svc sim agent datagen swarm)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${svc}/CMakeLists.txt)
    if(svc STREQUAL "sim" OR FDPE_BUILD_DDS)
      add_subdirectory(${svc})
    endif()
  endif()
endforeach()
