# The documents' figures: every generated table and figure of docs/benchmarks.md, README.md and
# docs/*.md must be what scripts/benchmarks.py renders from docs/benchmarks.json, and every figure
# of the prose must be shown in a table of docs/benchmarks.md (docs/benchmarks.md, "How to measure
# and record"). No build needed: python3 and the source tree.
add_test(NAME Docs.BenchmarkFiguresAreRenderedFromBenchmarksJson
         COMMAND ${FDPE_TEST_PYTHON3} ${FDPE_SOURCE_DIR}/scripts/benchmarks.py --root ${FDPE_SOURCE_DIR} check)
set_tests_properties(Docs.BenchmarkFiguresAreRenderedFromBenchmarksJson PROPERTIES LABELS "unit;docs" TIMEOUT 60)
