#!/usr/bin/env bash
# Usage: scripts/docker-base-image.sh [CACHE_DIR]        (default CACHE_DIR: <repo>/build/live)
#
# Makes sure the docker engine at $DOCKER_HOST (as given; unset = docker's default) has an image
# named debian:12, without any image registry: when `docker image inspect debian:12` fails, it
# builds (once, cached) a Debian 12 minbase rootfs from the host's apt mirror with
# scripts/live/base-rootfs.sh CACHE_DIR and imports it with `docker import`. Always uses
# /usr/bin/docker (another docker CLI may come first on PATH). Idempotent.
set -euo pipefail

DOCKER=/usr/bin/docker
die() { echo "docker-base-image.sh: $*" >&2; exit 1; }

[ $# -le 1 ] || die "usage: docker-base-image.sh [CACHE_DIR]"
HERE=$(cd "$(dirname "$0")" && pwd)
CACHE=${1:-$HERE/../build/live}
[ -x "$DOCKER" ] || die "$DOCKER not found (apt-get install docker.io)"

"$DOCKER" version >/dev/null 2>&1 \
  || die "docker engine not reachable at ${DOCKER_HOST:-the default socket} (start one: scripts/live/dockerd.sh start DIR)"

if "$DOCKER" image inspect debian:12 >/dev/null 2>&1; then
  echo "debian:12 present"
  exit 0
fi

START=$SECONDS
"$HERE/live/base-rootfs.sh" "$CACHE" || die "base rootfs (scripts/live/base-rootfs.sh $CACHE) failed"
mkdir -p "$CACHE"
CACHE=$(cd "$CACHE" && pwd)
[ -d "$CACHE/minbase" ] || die "no rootfs at $CACHE/minbase"

tar --numeric-owner -C "$CACHE/minbase" -c . | "$DOCKER" import - debian:12 >/dev/null \
  || die "docker import of $CACHE/minbase as debian:12 failed"
"$DOCKER" image inspect debian:12 >/dev/null 2>&1 || die "debian:12 missing after docker import"
echo "debian:12 imported from $CACHE/minbase in $((SECONDS - START)) s"
