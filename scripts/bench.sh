#!/usr/bin/env bash
# make bench: every benchmark of docs/benchmarks.md. Usage: scripts/bench.sh [BUILD_DIR] [--k100]
set -euo pipefail
cd "$(dirname "$0")/.."
exec python3 scripts/bench.py "$@"
