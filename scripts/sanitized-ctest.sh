#!/usr/bin/env bash
# Runs ctest in a sanitizer build (make test-asan, test-asan-ci, test-tsan; docs/sanitizers.md)
# with the project's runtime options and suppression files. The options are exported, so every
# process a test starts (fdpe-swarm, the agents and data generators it spawns) inherits them.
# Each report goes to BUILD_DIR/sanitizer-reports/<exe>.<pid> instead of the child's stderr, so a
# test that checks a child's stderr is unaffected, and a report from a process whose exit code no
# test looks at still counts: the run fails if ctest fails or if any report was written.
# Usage: sanitized-ctest.sh asan|tsan BUILD_DIR [CTEST_ARGS...]
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: sanitized-ctest.sh asan|tsan BUILD_DIR [CTEST_ARGS...]" >&2; exit 2; }
kind=$1 build=$2
shift 2
src=$(cd "$(dirname "$0")/.." && pwd)
supp=$src/tests/sanitizers
build=$(cd "$build" && pwd)
reports=$build/sanitizer-reports
rm -rf "$reports"
mkdir -p "$reports"
common="log_path=$reports/report:log_exe_name=1"
case $kind in
  asan)
    # Leaks are checked; the reviewed suppressions are in lsan.supp. UBSan findings abort.
    # new_delete_type_mismatch=0: Fast DDS 2.9.1 itself frees the block that
    # StatisticsReaderImpl::StatisticsReaderImpl() allocates (64 bytes) with a sized delete of
    # 56 bytes in RTPSReader::~RTPSReader(), on every DataReader deletion; both frames are in
    # libfastrtps.so.2.9, and this ASan has no suppression for that check, only the flag.
    # allocator_may_return_null=1: libhdf5 allocates sizes it reads from a corrupted file (in
    # H5C_protect, 0xc000000000b0 bytes for one of Hdf5Log.BadFilesAreRefused...'s mutations);
    # glibc's malloc returns NULL for them and libhdf5 reports an error, which is how the reading
    # child refuses the file. ASan's default aborts the child instead. With the flag ASan's
    # malloc returns NULL as glibc's does; every other report stays on.
    export ASAN_OPTIONS="detect_leaks=1:new_delete_type_mismatch=0:allocator_may_return_null=1:check_initialization_order=1:strict_init_order=1:$common"
    export LSAN_OPTIONS="suppressions=$supp/lsan.supp:print_suppressions=0"
    export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:$common"
    ;;
  tsan)
    export TSAN_OPTIONS="suppressions=$supp/tsan.supp:halt_on_error=1:second_deadlock_stack=1:$common"
    ;;
  *) echo "sanitized-ctest: unknown sanitizer $kind (asan or tsan)" >&2; exit 2 ;;
esac

rc=0
(cd "$build" && ctest --output-on-failure --no-tests=error "$@") || rc=$?
shopt -s nullglob
# With allocator_may_return_null a refused allocation is only a warning, and the process got
# NULL as it would without ASan (the libhdf5 case above): a report of nothing else is not a
# finding. It is still printed.
found=()
for f in "$reports"/*; do
  if [ -s "$f" ] && ! grep -qvE '^(==[^=]+)+==WARNING: AddressSanitizer failed to allocate 0x[0-9a-f]+ bytes$' "$f"; then
    echo "sanitized-ctest: $(basename "$f"): only refused allocations (allocator_may_return_null): $(head -1 "$f")" >&2
    continue
  fi
  found+=("$f")
done
if [ ${#found[@]} -gt 0 ]; then
  echo "sanitized-ctest: ${#found[@]} sanitizer report(s) in $reports:" >&2
  for f in "${found[@]}"; do
    echo "==== $f" >&2
    cat "$f" >&2
  done
  rc=1
fi
exit $rc
