#!/usr/bin/env bash
# Usage: scripts/live/base-rootfs.sh CACHE_DIR
#
# Builds, once, a Debian 12 (bookworm) `debootstrap --variant=minbase` rootfs in CACHE_DIR/minbase
# and writes the stamp CACHE_DIR/minbase.done last. With the stamp present it does nothing.
# The mirror is the host's (first `URIs:` of /etc/apt/sources.list.d/debian.sources, else the
# first `deb` line of /etc/apt/sources.list); inside the rootfs the apt sources are replaced by
# the host's and the host's /etc/apt/apt.conf.d/* are copied, so apt behaves as on the host.
# Builds in a temporary folder beside the result and renames it at the end: an interrupted run
# leaves no half rootfs. Needs root and debootstrap. Talks to nothing but the apt mirror.
set -euo pipefail

die() { echo "base-rootfs.sh: $*" >&2; exit 1; }

[ $# -eq 1 ] && [ -n "$1" ] || die "usage: base-rootfs.sh CACHE_DIR"
[ "$(id -u)" -eq 0 ] || die "must run as root (debootstrap)"
command -v debootstrap >/dev/null || die "debootstrap not installed (apt-get install debootstrap)"

# umount_below, remove_tree, begin_cached_build, end_cached_build
source "$(dirname "$0")/lib.sh"
begin_cached_build minbase "$1"

HOST_SOURCES=/etc/apt/sources.list.d/debian.sources
if [ -r "$HOST_SOURCES" ]; then
  MIRROR=$(awk '/^URIs:/{print $2; exit}' "$HOST_SOURCES")
elif [ -r /etc/apt/sources.list ]; then
  HOST_SOURCES=/etc/apt/sources.list
  # deb [options] URI suite components
  MIRROR=$(awk '$1=="deb"{i=2; if ($2 ~ /^\[/) {while ($i !~ /\]$/) i++; i++} print $i; exit}' "$HOST_SOURCES")
else
  die "no host apt sources (/etc/apt/sources.list.d/debian.sources or /etc/apt/sources.list)"
fi
[ -n "${MIRROR:-}" ] || die "no mirror URI found in $HOST_SOURCES"

echo "debootstrap minbase bookworm from $MIRROR into $TMP ..."
debootstrap --variant=minbase bookworm "$TMP" "$MIRROR" > "$CACHE/minbase.debootstrap.log" 2>&1 \
  || { tail -n 20 "$CACHE/minbase.debootstrap.log" >&2; die "debootstrap failed (log: $CACHE/minbase.debootstrap.log)"; }

# apt inside the image: the host's sources and settings.
rm -f "$TMP/etc/apt/sources.list" "$TMP"/etc/apt/sources.list.d/*
mkdir -p "$TMP/etc/apt/sources.list.d" "$TMP/etc/apt/apt.conf.d"
if [ "$HOST_SOURCES" = /etc/apt/sources.list ]; then
  cp /etc/apt/sources.list "$TMP/etc/apt/sources.list" || die "cannot copy host sources.list"
else
  cp "$HOST_SOURCES" "$TMP/etc/apt/sources.list.d/debian.sources" || die "cannot copy host debian.sources"
fi
if compgen -G '/etc/apt/apt.conf.d/*' >/dev/null; then
  cp -a /etc/apt/apt.conf.d/. "$TMP/etc/apt/apt.conf.d/" || die "cannot copy host apt.conf.d"
fi
# The lists debootstrap left behind belong to its own source; an image starts without lists.
rm -rf "$TMP"/var/lib/apt/lists/* "$TMP"/var/cache/apt/archives/*.deb
mkdir -p "$TMP/var/lib/apt/lists/partial"

end_cached_build
