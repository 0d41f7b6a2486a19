#!/usr/bin/env bash
# Installs the build into an empty prefix and checks the tree as a user would get it:
#   - the layout (binaries, units, sysusers, presets, profiles, /etc example, CMake package);
#   - every unit passes `systemd-analyze verify` with an EMPTY stderr (it exits 0 on an unknown
#     key, so the status proves nothing), installed and with the target and drop-ins that the
#     installed `fdpe-swarm systemd` writes for the installed /etc/fdpe/swarm.yaml; the check
#     itself is shown to catch a typo first;
#   - a tiny project builds against the tree with find_package(fdpe) and runs.
# Usage: install_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
BUILD=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
T=$(mktemp -d /tmp/fdpe-install-test.XXXXXX)
trap 'rm -rf "$T"' EXIT
P="$T/prefix with space"  # paths with a space must survive the units and the package
fail() { echo "install_test: $*" >&2; exit 1; }

cmake --install "$BUILD" --prefix "$P" > "$T/install.log" 2>&1 || { cat "$T/install.log"; fail "cmake --install failed"; }
for f in bin/fdpe-agent bin/fdpe-datagen bin/fdpe-sim bin/fdpe-swarm bin/fdpe-monitor \
         lib/systemd/system/fdpe-agent@.service lib/systemd/system/fdpe-datagen.service \
         lib/systemd/system/fdpe-swarm.target lib/systemd/system/fdpe-discovery-server@.service \
         lib/sysusers.d/fdpe.conf \
         share/fdpe/config/swarm-demo.yaml share/fdpe/config/small.yaml share/fdpe/config/dds/fdpe-profiles.xml \
         etc/fdpe/swarm.yaml etc/fdpe/dds/fdpe-profiles.xml \
         lib/cmake/fdpe/fdpeConfig.cmake lib/cmake/fdpe/fdpeConfigVersion.cmake include/fdpe/core/runner.hpp \
         share/doc/fdpe/deployment.md; do
  [ -e "$P/$f" ] || fail "missing $P/$f"
done
U="$P/lib/systemd/system"
grep -qxF "ExecStart=\"$P/bin/fdpe-agent\" --config \${FDPE_CONFIG} --id %i --state-dir /var/lib/fdpe/agent-%i --out /var/lib/fdpe/agent-%i/results" \
  "$U/fdpe-agent@.service" || fail "fdpe-agent@.service does not run $P/bin/fdpe-agent"
grep -qxF "Environment=\"FDPE_CONFIG=$P/etc/fdpe/swarm.yaml\"" "$U/fdpe-agent@.service" || fail "fdpe-agent@.service does not read $P/etc/fdpe/swarm.yaml"

# systemd-analyze verify, stderr captured: it must be empty.
verify() {  # verify DIR UNIT...
  local dir=$1; shift
  (cd "$dir" && SYSTEMD_UNIT_PATH="$dir:" systemd-analyze verify "$@") > "$T/verify.out" 2> "$T/verify.err" || true
  cat "$T/verify.err"
}
# First, that the check can fail: a copy with a typo'd key must be reported.
mkdir "$T/typo"
cp "$U"/* "$T/typo/"
echo "WatchDogSec=10" >> "$T/typo/fdpe-datagen.service"
[ -n "$(verify "$T/typo" "$T/typo/fdpe-datagen.service")" ] || fail "systemd-analyze verify did not report an unknown key"

err=$(verify "$U" "$U/fdpe-agent@1.service" "$U/fdpe-datagen.service" "$U/fdpe-swarm.target" \
  "$U/fdpe-discovery-server@0.service")
[ -z "$err" ] || fail "installed units: systemd-analyze verify printed: $err"

# The units of one host's swarm, as `fdpe-swarm systemd` writes them over the installed ones.
D="$T/units"
mkdir "$D"
cp "$U"/* "$D/"
"$P/bin/fdpe-swarm" systemd "$P/etc/fdpe/swarm.yaml" "$D" > "$T/generated.txt"
[ -f "$D/fdpe-agent@.service.d/50-fdpe-swarm.conf" ] || fail "fdpe-swarm systemd wrote no agent drop-in"
grep -q "^Wants=.*fdpe-agent@9.service" "$D/fdpe-swarm.target" || fail "the generated target does not want agent 9"
# Verifying the target loads every agent instance with its drop-ins.
err=$(verify "$D" "$D/fdpe-swarm.target")
[ -z "$err" ] || fail "generated units: systemd-analyze verify printed: $err"
echo "Bogus=1" >> "$D/fdpe-agent@.service.d/50-fdpe-swarm.conf"
[ -n "$(verify "$D" "$D/fdpe-swarm.target")" ] || fail "verifying the target did not read the agent drop-in"

# A consumer project.
# The consumer is built by the compiler that built the tree: a sanitizer build's static
# fdpe::core (docs/sanitizers.md) and a consumer of another compiler disagree on Eigen's
# allocator (gcc's ASan defines __SANITIZE_ADDRESS__, for which Eigen aligns by hand; clang 14
# does not), and ASan reports the mismatch as a heap-buffer-overflow.
CXX_OF_BUILD=$(sed -n 's/^CMAKE_CXX_COMPILER:[A-Z]*=//p' "$BUILD/CMakeCache.txt")
cmake -S "$SRC/tests/deploy/consumer" -B "$T/consumer" -DCMAKE_PREFIX_PATH="$P" \
  ${CXX_OF_BUILD:+"-DCMAKE_CXX_COMPILER=$CXX_OF_BUILD"} > "$T/consumer.log" 2>&1 ||
  { cat "$T/consumer.log"; fail "the consumer project does not configure against the installed tree"; }
cmake --build "$T/consumer" >> "$T/consumer.log" 2>&1 || { cat "$T/consumer.log"; fail "the consumer does not build"; }
"$T/consumer/consumer" | tee "$T/consumer.out"
grep -qx "fdpe-consumer: ok" "$T/consumer.out" || fail "the consumer did not run correctly"
# fdpe::sim (find_package(fdpe COMPONENTS sim)): the consumer's simulation of an installed preset
# has the bits of the installed fdpe-sim's final_theta.csv.
"$T/consumer/consumer-sim" "$P/share/fdpe/config/small.yaml" 20 > "$T/consumer-sim.out" || fail "consumer-sim failed"
"$P/bin/fdpe-sim" --config "$P/share/fdpe/config/small.yaml" --out "$T/sim" --epochs 20 --only fast_diffusion \
  --no-progress > /dev/null 2>&1 || fail "the installed fdpe-sim failed"
awk -F, 'NR > 1 && $1 == "fast_diffusion" { line = $1 "," $2; for (i = 3 + (NF - 2) / 2; i <= NF; ++i) line = line "," $i; print line }' \
  "$T/sim/final_theta.csv" > "$T/sim.hex"
[ -s "$T/sim.hex" ] && diff -u "$T/sim.hex" "$T/consumer-sim.out" ||
  fail "the consumer's fdpe::sim and the installed fdpe-sim disagree on the bits"
echo "install_test: fdpe::sim in a consumer gives the installed fdpe-sim's bits ($(wc -l < "$T/sim.hex") agents)"
"$P/bin/fdpe-agent" --help > /dev/null || fail "the installed fdpe-agent does not run"
echo "install_test: ok ($P)"
