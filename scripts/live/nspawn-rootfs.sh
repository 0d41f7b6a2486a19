#!/usr/bin/env bash
# Usage: scripts/live/nspawn-rootfs.sh CACHE_DIR
#
# Builds, once, CACHE_DIR/nspawn: a copy (cp -a) of the cached minbase rootfs (made by
# scripts/live/base-rootfs.sh CACHE_DIR, run here if needed) plus systemd, dbus and FDPE's
# runtime libraries, installed with chroot + apt-get from the host's apt mirror. The result
# boots with `systemd-nspawn --boot` (see /work/shared/OPS-NOTES.md). Writes the stamp
# CACHE_DIR/nspawn.done last; with the stamp present it does nothing. Builds in a temporary
# folder and renames it at the end: an interrupted run leaves no half rootfs. Needs root.
set -euo pipefail

PACKAGES=(
  systemd systemd-sysv dbus
  libfastrtps2.9 libfastcdr1 libyaml-cpp0.7 libspdlog1.10 libfmt9 libssl3 libsystemd0
  libtinyxml2-9 libfoonathan-memory0.7.2 libsqlite3-0 libhdf5-103-1
  procps iproute2
)

die() { echo "nspawn-rootfs.sh: $*" >&2; exit 1; }

[ $# -eq 1 ] && [ -n "$1" ] || die "usage: nspawn-rootfs.sh CACHE_DIR"
[ "$(id -u)" -eq 0 ] || die "must run as root (chroot, mount)"

HERE=$(cd "$(dirname "$0")" && pwd)
# umount_below, remove_tree, begin_cached_build, end_cached_build
source "$HERE/lib.sh"
# On any exit before the rename, the trap unmounts /proc and /dev and drops the half rootfs.
begin_cached_build nspawn "$1" "${PACKAGES[*]}"
"$HERE/base-rootfs.sh" "$CACHE" || die "base rootfs (scripts/live/base-rootfs.sh) failed"
cp -a "$CACHE/minbase/." "$TMP/" || die "cannot copy $CACHE/minbase to $TMP"

# No daemon may start during the install.
printf '#!/bin/sh\nexit 101\n' > "$TMP/usr/sbin/policy-rc.d"
chmod 755 "$TMP/usr/sbin/policy-rc.d"
# Name resolution for apt: the host's current resolver (the minbase's own copy is put back).
[ -e "$TMP/etc/resolv.conf" ] && mv "$TMP/etc/resolv.conf" "$TMP/etc/resolv.conf.fdpe-orig"
cp -L /etc/resolv.conf "$TMP/etc/resolv.conf" 2>/dev/null || true

mount --bind /proc "$TMP/proc" || die "cannot bind-mount /proc into $TMP"
mount --bind /dev "$TMP/dev" || die "cannot bind-mount /dev into $TMP"

in_root() {
  chroot "$TMP" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 \
    DEBIAN_FRONTEND=noninteractive "$@"
}
LOG="$CACHE/nspawn.apt.log"
echo "apt-get install ${PACKAGES[*]} into $TMP ..."
{ in_root apt-get update && in_root apt-get install -y --no-install-recommends "${PACKAGES[@]}"; } \
  > "$LOG" 2>&1 || { tail -n 20 "$LOG" >&2; die "apt-get in chroot failed (log: $LOG)"; }
in_root apt-get clean >> "$LOG" 2>&1 || die "apt-get clean in chroot failed (log: $LOG)"

umount_below "$TMP/dev"
umount_below "$TMP/proc"

rm -f "$TMP/usr/sbin/policy-rc.d"
rm -f "$TMP/etc/resolv.conf"
[ -e "$TMP/etc/resolv.conf.fdpe-orig" ] && mv "$TMP/etc/resolv.conf.fdpe-orig" "$TMP/etc/resolv.conf"
rm -rf "$TMP"/var/lib/apt/lists/* "$TMP"/var/cache/apt/archives/*.deb
mkdir -p "$TMP/var/lib/apt/lists/partial"
# As Debian's images: an empty /etc/machine-id (systemd makes one at boot, nspawn passes the
# container's), and dbus reads it through the usual symlink.
: > "$TMP/etc/machine-id"
rm -f "$TMP/var/lib/dbus/machine-id"
mkdir -p "$TMP/var/lib/dbus"
ln -s /etc/machine-id "$TMP/var/lib/dbus/machine-id"

end_cached_build
