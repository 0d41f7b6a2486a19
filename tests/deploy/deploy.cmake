# Deployment: the installed tree (layout, systemd-analyze verify with an empty stderr, a
# find_package(fdpe) consumer) and the compose files (in sync, accepted by docker-compose config).
# The live systemd and compose tests are in live.cmake (label "live", `make test-live`).
add_test(NAME Deploy.TheInstalledTreeVerifiesAndBuildsAConsumer
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/install_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR})
add_test(NAME Deploy.TheComposeFilesAreInSyncAndAcceptedByDockerCompose
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/compose_config_test.sh $<TARGET_FILE:fdpe-swarm> ${FDPE_SOURCE_DIR})
set_tests_properties(Deploy.TheInstalledTreeVerifiesAndBuildsAConsumer Deploy.TheComposeFilesAreInSyncAndAcceptedByDockerCompose
                     PROPERTIES LABELS "deploy" TIMEOUT 600)
# The Debian packages (make package): names, contents, conffiles, stripped binaries, lintian
# without errors. Installing them on a bare Debian 12 is Live.TheDebianPackageInstallsOnABareDebianAndRunsAPreset.
add_test(NAME Deploy.TheDebianPackagesAreCompleteAndLintianFindsNoError
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/package_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR})
set_tests_properties(Deploy.TheDebianPackagesAreCompleteAndLintianFindsNoError PROPERTIES LABELS "deploy" TIMEOUT 600)
