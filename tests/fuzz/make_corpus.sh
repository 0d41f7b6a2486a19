#!/usr/bin/env bash
# Regenerates the seed corpora in tests/fuzz/corpus/ (docs/fuzzing.md); `make fuzz-corpus` runs
# it after building the fuzz build. Usage: tests/fuzz/make_corpus.sh <fuzz build dir>
#   config/  the repository's configurations: config/*.yaml and the loader tests' tests/data/config
#   the rest fuzz_seed_gen writes: from a real in-process session, and (csv_log/) CSV logs that
#   the CSV reader takes or refuses where each says (see fuzz_seed_gen.cpp)
# Each folder is emptied first, so the corpus is exactly what this script writes, except the
# inputs of past findings (regression-*, docs/fuzzing.md), which are kept as they are.
set -euo pipefail
BUILD=${1:?usage: make_corpus.sh <fuzz build dir>}
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
CORPUS="$HERE/corpus"
KEEP=$(mktemp -d)
trap 'rm -rf "$KEEP"' EXIT
for d in config wire checkpoint checkpoint_file journal csv_log; do
  mkdir -p "$KEEP/$d"
  find "$CORPUS/$d" -maxdepth 1 -name 'regression-*' -exec cp -p {} "$KEEP/$d/" \; 2>/dev/null || true
  rm -rf "${CORPUS:?}/$d"
  mkdir -p "$CORPUS/$d"
  cp -p "$KEEP/$d"/. "$CORPUS/$d/" -r
done
cp "$ROOT"/config/*.yaml "$CORPUS/config/"
for f in "$ROOT"/tests/data/config/*.yaml; do cp "$f" "$CORPUS/config/test-$(basename "$f")"; done
"$BUILD/tests/fuzz/fuzz_seed_gen" "$CORPUS"
du -sh "$CORPUS" >&2
