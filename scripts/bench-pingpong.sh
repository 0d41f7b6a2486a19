#!/usr/bin/env bash
# Latency of one CombineVector between two participants (tests/bench/dds_pingpong.cpp): the raw
# Fast DDS round trip, the exchange's round trip, and the exchange's K=2 round.
#
#   scripts/bench-pingpong.sh [BUILD_DIR] [extra fdpe-dds-pingpong options...]
#
# Runs each path (raw, exchange, symmetric, raw-symmetric) cross-process (two processes) and intraprocess with
# the XML profiles of config/dds/fdpe-profiles.xml, printing one JSON line per run (median_us,
# p99_us, ...). Extra options (e.g. --pin, --dim 20) go to every run.
# SAMPLES (default 10000) and WARMUP (default 500) override the sample counts; RESULTS=file
# appends the lines to that file too. The binary is built with the tests (FDPE_BUILD_TESTS=ON,
# FDPE_BUILD_DDS=ON) and built here if missing.
set -euo pipefail
cd "$(dirname "$0")/.."

BUILD_DIR=${1:-build}
[ $# -gt 0 ] && shift
BIN="$BUILD_DIR/tests/fdpe-dds-pingpong"
PROFILES="$PWD/config/dds/fdpe-profiles.xml"
SAMPLES=${SAMPLES:-10000}
WARMUP=${WARMUP:-500}

if [ ! -x "$BIN" ]; then
  cmake --build "$BUILD_DIR" --target fdpe-dds-pingpong >&2
fi

for path in raw exchange symmetric raw-symmetric; do
for mode in process thread; do
  line=$("$BIN" --path "$path" --mode "$mode" --samples "$SAMPLES" --warmup "$WARMUP" --profiles "$PROFILES" "$@")
  echo "$line"
  if [ -n "${RESULTS:-}" ]; then echo "$line" >> "$RESULTS"; fi
done
done
