#!/usr/bin/env bash
# Usage: tests/deploy/package_test.sh BUILD_DIR SOURCE_DIR
#
# The Debian packages of this build (scripts/package.sh, CPack): both are written with the names
# and contents docs/deployment.md gives, lintian reports no error on either, the binaries are
# stripped, every file under /etc is a conffile, the postinst creates the sysusers user, and the
# runtime dependencies name the Fast DDS library. Installing them on a bare Debian 12 is
# tests/deploy/live_package_test.sh (label live).
set -uo pipefail
BUILD=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
T=$(mktemp -d /tmp/fdpe-package-test.XXXXXX)
trap 'rm -rf "$T"' EXIT
fail() { echo "package_test: $*" >&2; exit 1; }
for t in lintian dpkg-deb readelf cpack; do
  command -v "$t" > /dev/null || fail "$t missing: scripts/install-deps.sh"
done

VERSION=$("$BUILD/services/sim/fdpe-sim" --version | awk '{print $2}')
[ -n "$VERSION" ] || fail "fdpe-sim --version printed no version"
bash "$SRC/scripts/package.sh" "$BUILD" "$T/pkg" > "$T/paths" || fail "scripts/package.sh failed"
RUN="$T/pkg/fdpe_${VERSION}_amd64.deb"
DEV="$T/pkg/fdpe-dev_${VERSION}_amd64.deb"
[ -f "$RUN" ] && [ -f "$DEV" ] || fail "expected $(basename "$RUN") and $(basename "$DEV"), got: $(ls "$T/pkg")"

# lintian: warnings are allowed (the units' unusual WantedBy=fdpe-swarm.target), errors are not.
lintian --tag-display-limit 0 "$RUN" "$DEV" > "$T/lintian" 2>&1
if grep -q '^E: ' "$T/lintian"; then cat "$T/lintian" >&2; fail "lintian reports errors"; fi


dpkg-deb -x "$RUN" "$T/run" && dpkg-deb -e "$RUN" "$T/run-ctrl" || fail "cannot unpack $RUN"
dpkg-deb -x "$DEV" "$T/dev" || fail "cannot unpack $DEV"
for b in fdpe-agent fdpe-datagen fdpe-swarm fdpe-monitor fdpe-sim fdpe-value; do
  [ -x "$T/run/usr/bin/$b" ] || fail "fdpe has no /usr/bin/$b"
  [ -f "$T/run/usr/share/man/man1/$b.1.gz" ] || fail "fdpe has no manual page of $b (help2man)"
  ! readelf -S "$T/run/usr/bin/$b" | grep -q '\.symtab' || fail "/usr/bin/$b is not stripped"
done
for f in usr/lib/systemd/system/fdpe-agent@.service usr/lib/systemd/system/fdpe-datagen.service \
         usr/lib/systemd/system/fdpe-swarm.target usr/lib/systemd/system/fdpe-discovery-server@.service \
         usr/lib/sysusers.d/fdpe.conf usr/share/fdpe/config/small.yaml usr/share/fdpe/config/dds/fdpe-profiles.xml \
         etc/fdpe/swarm.yaml etc/fdpe/dds/fdpe-profiles.xml usr/share/doc/fdpe/copyright \
         usr/share/doc/fdpe/changelog.gz usr/share/doc/fdpe/CHANGELOG.md usr/share/doc/fdpe/README.md \
         usr/share/doc/fdpe/deployment.md; do
  [ -f "$T/run/$f" ] || fail "fdpe has no /$f"
done
# Every file under /etc is a conffile, and every conffile is in the package.
(cd "$T/run" && find etc -type f | sed 's|^|/|' | sort) > "$T/etc-files"
sort "$T/run-ctrl/conffiles" > "$T/conffiles"
diff -u "$T/etc-files" "$T/conffiles" > "$T/conffiles.diff" || { cat "$T/conffiles.diff" >&2; fail "conffiles differ from the files under /etc"; }
grep -q 'systemd-sysusers fdpe.conf' "$T/run-ctrl/postinst" || fail "the postinst does not run systemd-sysusers"
DEPENDS=$(dpkg-deb -f "$RUN" Depends)
for lib in libfastrtps2.9 libfastcdr1 libyaml-cpp0.7 libhdf5-103-1 libssl3 libsystemd0; do
  echo "$DEPENDS" | grep -q "$lib" || fail "fdpe's Depends lacks $lib: $DEPENDS"
done
# fdpe-dev: the headers, the static library and the CMake package.
find "$T/dev" -name 'libfdpe_core.a' | grep -q . || fail "fdpe-dev has no libfdpe_core.a"
[ -f "$T/dev/usr/include/fdpe/core/runner.hpp" ] || fail "fdpe-dev has no fdpe/core/runner.hpp"
find "$T/dev" -path '*cmake/fdpe/fdpeConfig.cmake' | grep -q . || fail "fdpe-dev has no fdpeConfig.cmake"
find "$T/dev" -name 'libfdpe_sim.a' | grep -q . || fail "fdpe-dev has no libfdpe_sim.a"
[ -f "$T/dev/usr/include/fdpe/sim/simulator.hpp" ] || fail "fdpe-dev has no fdpe/sim/simulator.hpp"
[ -f "$T/dev/usr/share/doc/fdpe-dev/copyright" ] || fail "fdpe-dev has no copyright file"
[ -z "$(find "$T/dev" -path '*/bin/*' -type f)" ] || fail "fdpe-dev carries binaries"
echo "package_test: $(basename "$RUN") and $(basename "$DEV"): lintian $(grep -c '^W: ' "$T/lintian") warnings, 0 errors"
