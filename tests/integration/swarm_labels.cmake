# CTest include file, run after test_swarm's discovered-tests file (see swarm.cmake): labels and
# timeout for every discovered swarm test. test_swarm_TESTS is the list that file defines.
if(test_swarm_TESTS)
  set_tests_properties(${test_swarm_TESTS} PROPERTIES LABELS "integration;swarm" TIMEOUT 900)
endif()
