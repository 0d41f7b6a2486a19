# Live deployment tests (label "live", `make test-live`; not in `make test`): systemd booted as
# PID 1 in systemd-nspawn, and a docker-compose swarm on a Docker engine the test starts. Both
# need root and the packages of `scripts/install-deps.sh --live`; docs/deployment.md.
add_test(NAME Live.SystemdSwarmSurvivesKillAndStopBitIdentical
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/live_systemd_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR})
set_tests_properties(Live.SystemdSwarmSurvivesKillAndStopBitIdentical PROPERTIES LABELS "live" TIMEOUT 1200 RUN_SERIAL ON)
add_test(NAME Live.ComposeSwarmSurvivesKillBitIdentical
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/live_compose_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR})
set_tests_properties(Live.ComposeSwarmSurvivesKillBitIdentical PROPERTIES LABELS "live" TIMEOUT 2400 RUN_SERIAL ON)
add_test(NAME Live.SystemdOnTwoHostsSurvivesKillAndStopBitIdentical
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/live_systemd_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR} 2)
set_tests_properties(Live.SystemdOnTwoHostsSurvivesKillAndStopBitIdentical PROPERTIES LABELS "live" TIMEOUT 1200 RUN_SERIAL ON)
add_test(NAME Live.TheDebianPackageInstallsOnABareDebianAndRunsAPreset
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/live_package_test.sh ${CMAKE_BINARY_DIR} ${FDPE_SOURCE_DIR})
set_tests_properties(Live.TheDebianPackageInstallsOnABareDebianAndRunsAPreset PROPERTIES LABELS "live" TIMEOUT 1200 RUN_SERIAL ON)
