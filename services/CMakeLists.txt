# Thin mains. Each subdirectory builds one executable.
include(GNUInstallDirs)
foreach(svc sim value agent datagen swarm monitor)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${svc}/CMakeLists.txt)
    if(svc STREQUAL "sim" OR svc STREQUAL "value" OR FDPE_BUILD_DDS)
      add_subdirectory(${svc})
    endif()
  endif()
endforeach()

foreach(exe fdpe-sim fdpe-value fdpe-agent fdpe-datagen fdpe-swarm fdpe-monitor)
  if(TARGET ${exe})
    install(TARGETS ${exe} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT fdpe)
  endif()
endforeach()

# Manual pages (man 1 fdpe-agent, ...), written by help2man from each binary's --help and
# --version at build time, compressed as Debian wants (gzip -9n), installed with the binaries.
find_program(HELP2MAN help2man)
if(HELP2MAN)
  set(FDPE_MAN_DESCRIPTION_fdpe-sim "the FDPE simulator: K in-process agents")
  set(FDPE_MAN_DESCRIPTION_fdpe-value "V(s) of an FDPE value file")
  set(FDPE_MAN_DESCRIPTION_fdpe-agent "one agent of an FDPE swarm over Fast DDS")
  set(FDPE_MAN_DESCRIPTION_fdpe-datagen "the FDPE data generator")
  set(FDPE_MAN_DESCRIPTION_fdpe-swarm "run, check and deploy FDPE swarms")
  set(FDPE_MAN_DESCRIPTION_fdpe-monitor "follow an FDPE swarm from its logs or its status topic")
  set(pages)
  foreach(exe fdpe-sim fdpe-value fdpe-agent fdpe-datagen fdpe-swarm fdpe-monitor)
    if(TARGET ${exe})
      set(page ${CMAKE_CURRENT_BINARY_DIR}/man/${exe}.1.gz)
      add_custom_command(OUTPUT ${page}
        COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/man
        COMMAND ${HELP2MAN} --no-info --no-discard-stderr --name "${FDPE_MAN_DESCRIPTION_${exe}}"
                --output ${CMAKE_CURRENT_BINARY_DIR}/man/${exe}.1 $<TARGET_FILE:${exe}>
        COMMAND gzip -9nf ${CMAKE_CURRENT_BINARY_DIR}/man/${exe}.1
        DEPENDS ${exe}
        COMMENT "Writing the manual page of ${exe} (help2man)"
        VERBATIM)
      list(APPEND pages ${page})
    endif()
  endforeach()
  add_custom_target(fdpe_man_pages ALL DEPENDS ${pages})
  install(FILES ${pages} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1 COMPONENT fdpe)
else()
  message(STATUS "help2man not found: no manual pages (scripts/install-deps.sh installs it)")
endif()
