#!/usr/bin/env bash
# Usage: scripts/record-preset-bits.sh [BUILD_DIR] [PRESET...]
#
# Records the SHA-256 of the final_theta.csv that BUILD_DIR's fdpe-sim (default: build) writes for
# each preset config/PRESET.yaml, into tests/data/preset-final-theta.sha256, which
# Presets.FinalThetaIsByteIdenticalToTheRecordedBits (tests/unit/test_sim.cpp) compares against.
# Run it only when a change of the simulator's results is intended, and say why in the commit that
# changes the file; a refactoring must leave the file as it is.
#
# PRESET... (names without .yaml) defaults to the presets the file lists now, or to every
# config/*.yaml when there is no file yet. Named presets are recorded anew (or added) and the
# file's other lines are kept as they are. Keep out presets whose fdpe-sim run takes more than a
# few seconds in a plain build (the test is labelled unit).
# The file's comment lines name the fdpe-sim build (version and commit) that recorded it.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${1:-build}
[ $# -gt 0 ] && shift
FILE=tests/data/preset-final-theta.sha256
SIM=$BUILD_DIR/services/sim/fdpe-sim
[ -x "$SIM" ] || { echo "record-preset-bits.sh: no $SIM (build it: cmake --build $BUILD_DIR --target fdpe-sim)" >&2; exit 1; }

if [ $# -gt 0 ]; then
  presets=("$@")
elif [ -f "$FILE" ]; then
  mapfile -t presets < <(grep -v -e '^#' -e '^[[:space:]]*$' "$FILE" | awk '{print $2}')
else
  presets=()
  for f in config/*.yaml; do presets+=("$(basename "$f" .yaml)"); done
fi
[ ${#presets[@]} -gt 0 ] || { echo "record-preset-bits.sh: no presets to record" >&2; exit 1; }

tmp=$(mktemp -d "${TMPDIR:-/tmp}/fdpe-preset-bits-XXXXXX")
trap 'rm -rf "$tmp"' EXIT
build=$("$SIM" --version)
# The file's lines, in its order, each replaced below when its preset is recorded anew.
declare -A hash_of=()
order=()
if [ -f "$FILE" ]; then
  while read -r h p; do
    hash_of[$p]=$h
    order+=("$p")
  done < <(grep -v -e '^#' -e '^[[:space:]]*$' "$FILE")
fi
for p in "${presets[@]}"; do
  [ -f "config/$p.yaml" ] || { echo "record-preset-bits.sh: no config/$p.yaml" >&2; exit 1; }
  rc=0
  start=$(date +%s.%N)
  "$SIM" --config "config/$p.yaml" --out "$tmp/$p" --no-progress >"$tmp/$p.out" 2>"$tmp/$p.err" || rc=$?
  # 0 ok, 4 diverged (auv-paper diverges by design: its final theta is recorded all the same).
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 4 ]; then
    echo "record-preset-bits.sh: fdpe-sim on config/$p.yaml exited $rc:" >&2
    cat "$tmp/$p.err" >&2
    exit 1
  fi
  hash=$(sha256sum "$tmp/$p/final_theta.csv" | awk '{print $1}')
  printf '%-24s %s  (%.1f s, exit %d)\n' "$p" "$hash" "$(echo "$(date +%s.%N) - $start" | bc)" "$rc"
  [ -n "${hash_of[$p]+set}" ] || order+=("$p")
  hash_of[$p]=$hash
done

{
  echo "# SHA-256 of the final_theta.csv that fdpe-sim writes for each preset (fdpe-sim --config"
  echo "# config/<preset>.yaml --out DIR --no-progress), one \"<sha256>  <preset>\" a line. Checked by"
  echo "# Presets.FinalThetaIsByteIdenticalToTheRecordedBits (tests/unit/test_sim.cpp)."
  echo "# Last recorded by scripts/record-preset-bits.sh with $build, for: ${presets[*]}."
  echo "# Change it only when a change of results is intended: scripts/record-preset-bits.sh BUILD_DIR,"
  echo "# and the commit says why."
  for p in "${order[@]}"; do printf '%s  %s\n' "${hash_of[$p]}" "$p"; done
} >"$FILE"
echo "wrote $FILE"
