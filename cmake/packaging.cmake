# Debian packages (`make package`, docs/deployment.md "Packages"): CPack's DEB generator writes
#   fdpe_<version>_amd64.deb      the binaries (stripped), systemd units, sysusers file, DDS
#                                 profiles and presets (/usr/share/fdpe), docs, /etc/fdpe as conffiles
#   fdpe-dev_<version>_amd64.deb  the headers, the static fdpe::core and fdpe::sim, their CMake package
# The runtime dependencies come from dpkg-shlibdeps (the shared libraries the binaries link), so
# that `apt-get install ./fdpe_<version>_amd64.deb` on a bare Debian 12 pulls in everything.
set(FDPE_DEB_MAINTAINER "FDPE developers <fdpe@example.org>")
set(FDPE_DEB_DIR ${CMAKE_CURRENT_BINARY_DIR}/debian)
file(MAKE_DIRECTORY ${FDPE_DEB_DIR})

# Debian wants a copyright file and a Debian-format changelog, compressed without a timestamp
# (gzip -9n), in /usr/share/doc/<package> of every package. The changelog's date is the git
# commit's (SOURCE_DATE_EPOCH when set), so that two builds of one commit write the same package.
if(DEFINED ENV{SOURCE_DATE_EPOCH})
  set(FDPE_DEB_EPOCH $ENV{SOURCE_DATE_EPOCH})
else()
  execute_process(COMMAND git -C ${CMAKE_CURRENT_SOURCE_DIR} log -1 --format=%ct
                  OUTPUT_VARIABLE FDPE_DEB_EPOCH OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE rc ERROR_QUIET)
  if(NOT rc EQUAL 0 OR FDPE_DEB_EPOCH STREQUAL "")
    set(FDPE_DEB_EPOCH 0)
  endif()
endif()
execute_process(COMMAND date -u -R -d @${FDPE_DEB_EPOCH} OUTPUT_VARIABLE FDPE_DEB_DATE OUTPUT_STRIP_TRAILING_WHITESPACE)
file(WRITE ${FDPE_DEB_DIR}/changelog
"fdpe (${PROJECT_VERSION}) unstable; urgency=medium

  * Version ${PROJECT_VERSION}: see /usr/share/doc/fdpe/CHANGELOG.md.

 -- ${FDPE_DEB_MAINTAINER}  ${FDPE_DEB_DATE}
")
execute_process(COMMAND gzip -9nf -k ${FDPE_DEB_DIR}/changelog RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "gzip -9n of ${FDPE_DEB_DIR}/changelog failed")
endif()
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/LICENSE FDPE_LICENSE_TEXT)
string(REGEX REPLACE "\n\n" "\n.\n" FDPE_LICENSE_DEB "${FDPE_LICENSE_TEXT}")
string(REGEX REPLACE "\n" "\n " FDPE_LICENSE_DEB "${FDPE_LICENSE_DEB}")
file(WRITE ${FDPE_DEB_DIR}/copyright
"Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: fdpe
Source: https://github.com/fdpe/fdpe

Files: *
Copyright: 2026 FDPE developers
License: Apache-2.0

License: Apache-2.0
 On Debian systems, the full text of the Apache License 2.0 is in
 /usr/share/common-licenses/Apache-2.0.
")
foreach(pkg fdpe fdpe-dev)
  if(pkg STREQUAL "fdpe")
    set(comp fdpe)
  else()
    set(comp dev)
  endif()
  install(FILES ${FDPE_DEB_DIR}/copyright ${FDPE_DEB_DIR}/changelog.gz
          DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/${pkg} COMPONENT ${comp})
endforeach()

# Maintainer scripts: the discovery server's user (sysusers), and systemd told of the units.
file(WRITE ${FDPE_DEB_DIR}/postinst
"#!/bin/sh
set -e
if [ \"$1\" = configure ]; then
  if command -v systemd-sysusers >/dev/null 2>&1; then
    systemd-sysusers fdpe.conf
  fi
  if [ -d /run/systemd/system ]; then
    systemctl daemon-reload >/dev/null 2>&1 || true
  fi
fi
")
file(WRITE ${FDPE_DEB_DIR}/postrm
"#!/bin/sh
set -e
if [ -d /run/systemd/system ]; then
  systemctl daemon-reload >/dev/null 2>&1 || true
fi
")
file(CHMOD ${FDPE_DEB_DIR}/postinst ${FDPE_DEB_DIR}/postrm
     PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
# What the install puts in /etc/fdpe (CMakeLists.txt): the operator's, kept across upgrades. A
# file added to config/dds must be listed here too (lintian: file-in-etc-not-marked-as-conffile).
set(FDPE_CONFFILES "/etc/fdpe/swarm.yaml\n/etc/fdpe/dds/fdpe-profiles.xml\n")
file(WRITE ${FDPE_DEB_DIR}/conffiles "${FDPE_CONFFILES}")

# CPack packages what is built and builds nothing itself (`make package` builds first): without
# this its preinstall step would rebuild the tree, and relink the binaries under any test that is
# running them (Deploy.TheDebianPackagesAreCompleteAndLintianFindsNoError runs in `make test`).
set(CMAKE_SKIP_INSTALL_ALL_DEPENDENCY TRUE)
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME fdpe)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR "FDPE developers")
set(CPACK_PACKAGE_CONTACT "${FDPE_DEB_MAINTAINER}")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL fdpe dev)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_HOMEPAGE "https://github.com/fdpe/fdpe")
set(CPACK_DEBIAN_FDPE_PACKAGE_NAME fdpe)
set(CPACK_DEBIAN_FDPE_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_FDPE_PACKAGE_RECOMMENDS "systemd, gnuplot-nox | gnuplot, fastdds-tools")
set(CPACK_DEBIAN_FDPE_PACKAGE_SUGGESTS "docker-compose")
set(CPACK_DEBIAN_FDPE_PACKAGE_CONTROL_EXTRA
    "${FDPE_DEB_DIR}/postinst;${FDPE_DEB_DIR}/postrm;${FDPE_DEB_DIR}/conffiles")
set(CPACK_DEBIAN_FDPE_DESCRIPTION
"policy evaluation across a robot swarm over DDS, without a fusion centre
FDPE evaluates a reinforcement-learning policy from each robot's own logged
data, with no fusion centre: every robot runs one agent process, and agents
that discover each other over Fast DDS combine their estimates with their
graph neighbours only (Fast Diffusion for Policy Evaluation: exact diffusion
with AVRG variance reduction). This package has the agent, the data
generator, the launcher fdpe-swarm, fdpe-monitor, fdpe-sim and fdpe-value,
systemd units (one per robot), the DDS profiles and the presets.")
set(CPACK_DEBIAN_DEV_PACKAGE_NAME fdpe-dev)
set(CPACK_DEBIAN_DEV_PACKAGE_ARCHITECTURE amd64)
# fdpe::core needs Eigen; the sim component's static libraries need what they link.
set(CPACK_DEBIAN_DEV_PACKAGE_DEPENDS
    "libeigen3-dev (>= 3.3), libyaml-cpp-dev, libhdf5-dev, libssl-dev, libspdlog-dev, nlohmann-json3-dev, libcli11-dev, libsystemd-dev, pkg-config")
set(CPACK_DEBIAN_DEV_PACKAGE_SECTION libdevel)
set(CPACK_DEBIAN_DEV_DESCRIPTION
"FDPE's numerical core and simulator for C++ projects
The headers, static libraries and CMake package of fdpe::core (the per-agent
state machines of Fast Diffusion for Policy Evaluation, Diffusion GTD2 and
ALG2, and the driver that runs them; Eigen only) and of fdpe::sim (the
in-process simulator with the scenarios and the YAML loader):
find_package(fdpe COMPONENTS sim) and link fdpe::core or fdpe::sim.")
include(CPack)
