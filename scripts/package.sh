#!/usr/bin/env bash
# Usage: scripts/package.sh BUILD_DIR [OUT_DIR]
#
# Writes the Debian packages of the build in BUILD_DIR (CPack, cmake/packaging.cmake) to OUT_DIR
# (default BUILD_DIR/packages): fdpe_<version>_amd64.deb and fdpe-dev_<version>_amd64.deb, and
# prints their paths. CPack's staging tree goes to OUT_DIR/_CPack_Packages, so two OUT_DIRs
# never share one. `make package` runs it.
set -euo pipefail
die() { echo "package.sh: $*" >&2; exit 1; }
[ $# -ge 1 ] || die "usage: package.sh BUILD_DIR [OUT_DIR]"
BUILD=$(cd "$1" && pwd) || die "no build folder $1"
OUT=${2:-$BUILD/packages}
[ -f "$BUILD/CPackConfig.cmake" ] || die "$BUILD has no CPackConfig.cmake: configure and build it first (make build)"
command -v dpkg-shlibdeps > /dev/null || die "dpkg-shlibdeps missing (apt-get install dpkg-dev)"
mkdir -p "$OUT"
rm -f "$OUT"/fdpe_*.deb "$OUT"/fdpe-dev_*.deb
LOG="$OUT/cpack.log"
cpack -G DEB --config "$BUILD/CPackConfig.cmake" -B "$OUT" > "$LOG" 2>&1 || { tail -n 30 "$LOG" >&2; die "cpack failed (log: $LOG)"; }
n=0
for f in "$OUT"/fdpe_*_amd64.deb "$OUT"/fdpe-dev_*_amd64.deb; do
  [ -f "$f" ] || die "cpack wrote no $(basename "$f") (log: $LOG)"
  echo "$f"
  n=$((n + 1))
done
[ "$n" = 2 ] || die "expected 2 packages, found $n (log: $LOG)"
