#!/usr/bin/env bash
# Runs each fuzzer for a set time on a fresh copy of its seed corpus (docs/fuzzing.md); `make fuzz`
# and `make fuzz-smoke` call it. Usage:
#   tests/fuzz/run.sh <build dir> <seconds per fuzzer> <fuzzer name>...
# Per fuzzer, in <build dir>/fuzz-runs/<name>/: corpus/ (the seeds, then what libFuzzer adds; the
# repository's tests/fuzz/corpus is never written), artifacts/ (crash-*, leak-*, timeout-*,
# oom-* inputs), fuzz.log. Then <build dir>/fuzz-runs/summary.txt holds one line per fuzzer
# (executions, exec/s, cov, ft, corpus). Fuzzers run one after the other under $FUZZ_NICE
# (default "nice -n 19"). Exit 1 when any fuzzer found something (its log tail and artifacts are
# printed), 2 on a usage error.
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: run.sh <build dir> <seconds per fuzzer> <fuzzer>..." >&2
  exit 2
fi
BUILD=$1
SECONDS_EACH=$2
shift 2
HERE=$(cd "$(dirname "$0")" && pwd)
RUNS="$BUILD/fuzz-runs"
RSS_LIMIT_MB=2048   # libFuzzer's default; an input needing more is an out-of-memory finding
TIMEOUT_S=10        # one input taking longer is a timeout finding
read -r -a NICE <<< "${FUZZ_NICE:-nice -n 19}"
mkdir -p "$RUNS"
: > "$RUNS/summary.txt"
failed=()
for name in "$@"; do
  bin="$BUILD/tests/fuzz/fuzz_$name"
  [ -x "$bin" ] || { echo "run.sh: $bin is not built" >&2; exit 2; }
  dir="$RUNS/$name"
  rm -rf "$dir"
  mkdir -p "$dir/corpus" "$dir/artifacts"
  cp "$HERE/corpus/$name/"* "$dir/corpus/"
  seeds=$(ls "$dir/corpus" | wc -l)
  dict=()
  [ -f "$HERE/$name.dict" ] && dict=(-dict="$HERE/$name.dict")
  echo "fuzz: $name for ${SECONDS_EACH}s from $seeds seeds ($dir)" >&2
  status=0
  "${NICE[@]}" "$bin" -max_total_time="$SECONDS_EACH" -rss_limit_mb="$RSS_LIMIT_MB" -timeout="$TIMEOUT_S" \
    -artifact_prefix="$dir/artifacts/" -print_final_stats=1 "${dict[@]}" "$dir/corpus" > "$dir/fuzz.log" 2>&1 ||
    status=$?
  # libFuzzer's last status line ("#N DONE cov: .. ft: .. corp: n/size ...") and final stats.
  done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "$dir/fuzz.log" | tail -n 1 || true)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$dir/fuzz.log" | tail -n 1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$dir/fuzz.log" | tail -n 1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<< "$done_line")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<< "$done_line")
  corp=$(sed -n 's/.* corp: \([^ ]*\).*/\1/p' <<< "$done_line")
  artifacts=$(ls "$dir/artifacts" | wc -l)
  line="$name seconds=$SECONDS_EACH executions=${execs:-?} exec_per_s=${rate:-?} cov=${cov:-?} ft=${ft:-?} corpus=${corp:-?} findings=$artifacts exit=$status"
  echo "$line" >> "$RUNS/summary.txt"
  echo "fuzz: $line" >&2
  if [ "$status" -ne 0 ] || [ "$artifacts" -ne 0 ]; then
    failed+=("$name")
    tail -n 60 "$dir/fuzz.log" >&2
    ls -l "$dir/artifacts" >&2
  fi
done
if [ ${#failed[@]} -ne 0 ]; then
  echo "fuzz: findings in ${failed[*]} (artifacts under $RUNS/<name>/artifacts; docs/fuzzing.md says what to do)" >&2
  exit 1
fi
echo "fuzz: no findings ($RUNS/summary.txt)" >&2
