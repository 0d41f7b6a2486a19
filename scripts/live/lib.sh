# Shared by the live-test scripts (scripts/live/*.sh, tests/deploy/live_*_test.sh): source it.

# Unmount whatever is mounted at or below $1, deepest first.
umount_below() {
  local t
  findmnt -rn -o TARGET | awk -v p="$1" '$0==p || index($0, p"/")==1' | sort -r |
    while read -r t; do umount "$t" 2>/dev/null || umount -l "$t"; done
}

# Removes a build folder, never crossing into a mount (a bound /dev!) that could not be unmounted.
remove_tree() {
  umount_below "$1"
  if findmnt -rn -o TARGET | awk -v p="$1" 'index($0, p"/")==1{f=1} END{exit !f}'; then
    echo "$(basename "$0"): mounts remain under $1; not removing it" >&2; return 1
  fi
  rm -rf --one-file-system "$1"
}

# Sets DOMAIN to a DDS domain that no other test process on this host holds: an exclusive flock
# on /tmp/fdpe-dds-domain-<d>.lock (as tests/support/process.hpp takes them), kept by an open
# descriptor until this shell exits. Returns 1 when all of 100..219 are taken.
take_dds_domain() {
  local d fd
  DOMAIN=""
  for d in $(seq 100 219); do
    exec {fd}> "/tmp/fdpe-dds-domain-$d.lock"
    if flock -n "$fd"; then DOMAIN=$d; return 0; fi
    exec {fd}>&-
  done
  return 1
}

# wait_for SECONDS DESCRIPTION COMMAND...: runs COMMAND every 0.3 s until it succeeds; after
# SECONDS calls the caller's `fail` with "waited SECONDS s for: DESCRIPTION".
wait_for() {
  local limit=$1 what=$2; shift 2
  local end=$((SECONDS + limit))
  until "$@"; do
    [ $SECONDS -lt $end ] || fail "waited ${limit} s for: $what"
    sleep 0.3
  done
}

# A cache entry built once: CACHE_DIR/NAME, with the stamp CACHE_DIR/NAME.done written last.
# begin_cached_build NAME CACHE_DIR [KEY] sets CACHE, OUT, STAMP and START, and exits 0 (saying
# so) when the entry is there and its stamp holds KEY (what the entry was built from, e.g. its
# package list: a changed list rebuilds it); otherwise it removes the leftovers of an interrupted build and makes
# TMP, a temporary folder beside OUT that the EXIT trap removes (unmounting what is still
# mounted under it). end_cached_build renames TMP to OUT and writes the stamp. Uses the caller's
# `die`.
begin_cached_build() {
  local name=$1 old
  KEY=${3:-}
  mkdir -p "$2" || die "cannot create cache dir $2"
  CACHE=$(cd "$2" && pwd)
  OUT="$CACHE/$name"
  STAMP="$CACHE/$name.done"
  if [ -e "$STAMP" ] && [ -d "$OUT" ] && [ "$(cat "$STAMP")" = "$KEY" ]; then
    echo "$name rootfs cached: $OUT"
    exit 0
  fi
  START=$SECONDS
  # Leftovers of an interrupted run: temp folders, or a renamed rootfs without its stamp.
  for old in "$CACHE/.$name.tmp."*; do
    if [ -e "$old" ]; then remove_tree "$old" || die "cannot remove leftover $old"; fi
  done
  rm -f "$STAMP"
  if [ -e "$OUT" ]; then remove_tree "$OUT" || die "cannot remove incomplete $OUT"; fi
  TMP=$(mktemp -d "$CACHE/.$name.tmp.XXXXXX") || die "cannot create temp dir in $CACHE"
  trap 'remove_tree "$TMP" || true' EXIT
  trap 'exit 130' INT; trap 'exit 143' TERM HUP   # so that the EXIT trap runs
  chmod 755 "$TMP"
}
end_cached_build() {
  mv -T "$TMP" "$OUT" || die "cannot rename $TMP to $OUT"
  trap - EXIT
  printf '%s' "$KEY" > "$STAMP"
  echo "$(basename "$OUT") rootfs built in $((SECONDS - START)) s: $OUT ($(du -sh --one-file-system "$OUT" | cut -f1))"
}
