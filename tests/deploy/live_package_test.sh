#!/usr/bin/env bash
# Usage: tests/deploy/live_package_test.sh BUILD_DIR SOURCE_DIR
#
# `apt-get install ./fdpe_<version>_amd64.deb` on a bare Debian 12: a copy of the cached
# debootstrap minbase rootfs (scripts/live/base-rootfs.sh), entered with chroot, gets this
# build's package from apt, which pulls in every runtime dependency from the host's mirror. Then,
# inside it: `fdpe-sim --version` prints this build's version, where systemd is installed the
# postinst made the discovery server's user, and `fdpe-swarm up` of the preset /usr/share/fdpe/config/small.yaml (with this
# test's DDS domain) ends with the simulator's bits. Needs root, debootstrap and the apt mirror.
set -uo pipefail
BUILD=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
# take_dds_domain, remove_tree, umount_below
source "$SRC/scripts/live/lib.sh"
[ "$(id -u)" -eq 0 ] || { echo "live_package_test: needs root (chroot, mount)" >&2; exit 1; }
T=$(mktemp -d /tmp/fdpe-live-package.XXXXXX)
R="$T/rootfs"
fail() { echo "live_package_test: $*" >&2; exit 1; }
cleanup() { remove_tree "$T"; }
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

VERSION=$("$BUILD/services/sim/fdpe-sim" --version | awk '{print $2}')
bash "$SRC/scripts/package.sh" "$BUILD" "$T/pkg" > /dev/null || fail "scripts/package.sh failed"
bash "$SRC/scripts/live/base-rootfs.sh" "$BUILD/live" > "$T/rootfs.log" 2>&1 || { cat "$T/rootfs.log"; fail "base rootfs"; }
cp -a "$BUILD/live/minbase" "$R" || fail "cannot copy the minbase rootfs"
[ ! -e "$R/usr/bin/fdpe-sim" ] && ! chroot "$R" dpkg-query -W libfastrtps2.9 > /dev/null 2>&1 ||
  fail "the minbase rootfs is not bare: it already has FDPE or Fast DDS"
cp "$T/pkg/fdpe_${VERSION}_amd64.deb" "$R/tmp/" || fail "no fdpe_${VERSION}_amd64.deb"
printf '#!/bin/sh\nexit 101\n' > "$R/usr/sbin/policy-rc.d" && chmod 755 "$R/usr/sbin/policy-rc.d"
cp -L /etc/resolv.conf "$R/etc/resolv.conf" 2>/dev/null || true
mount --bind /proc "$R/proc" && mount --bind /dev "$R/dev" || fail "cannot bind /proc and /dev into the rootfs"
in_root() {
  chroot "$R" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 HOME=/root \
    DEBIAN_FRONTEND=noninteractive "$@"
}
{ in_root apt-get update && in_root apt-get install -y --no-install-recommends "/tmp/fdpe_${VERSION}_amd64.deb"; } > "$T/apt.log" 2>&1 ||
  { tail -n 30 "$T/apt.log"; fail "apt-get install ./fdpe_${VERSION}_amd64.deb"; }
grep -q "Setting up fdpe (${VERSION})" "$T/apt.log" || { tail -n 30 "$T/apt.log"; fail "apt-get did not set up fdpe"; }

OUT=$(in_root fdpe-sim --version) || fail "fdpe-sim --version failed inside the rootfs"
echo "$OUT" | grep -Eq "^fdpe-sim ${VERSION//./\\.} \(commit [0-9a-f]{12}(-dirty)?\)$" ||
  fail "fdpe-sim --version printed '$OUT'"
[ "$OUT" = "$("$BUILD/services/sim/fdpe-sim" --version)" ] || fail "the package's fdpe-sim is not this build's: $OUT"
# A bare Debian has no systemd (fdpe only recommends it): the postinst then makes no user, and
# the live systemd test checks the user where systemd-sysusers exists.
if [ -x "$R/usr/bin/systemd-sysusers" ]; then
  in_root getent passwd fdpe > /dev/null || fail "the postinst did not create the user fdpe (systemd-sysusers)"
fi

take_dds_domain || fail "no free DDS test domain in 100..219"
P=/usr/share/fdpe/config
sed -e "s/^  domain: .*/  domain: $DOMAIN/" -e "s|^  dir: .*|  dir: /tmp/results|" -e "s/^  epochs: .*/  epochs: 30/" \
  "$R$P/small.yaml" > "$R$P/package-test.yaml"
grep -q "^  domain: $DOMAIN$" "$R$P/package-test.yaml" || fail "config/small.yaml changed shape: cannot set the domain"
in_root fdpe-swarm up "$P/package-test.yaml" --no-progress > "$T/swarm.out" 2> "$T/swarm.err" ||
  { tail -n 20 "$T/swarm.err"; cat "$T/swarm.out"; fail "fdpe-swarm up of the preset failed inside the rootfs"; }
[ -f "$R/tmp/results/summary.json" ] || fail "no summary.json"
# Every run's every agent equals the simulator bit for bit (the launcher's own check).
python3 -c 'import json, sys
b = json.load(open(sys.argv[1]))["extra"]["bit_identical_to_simulator"]
sys.exit(0 if b and all(b.values()) else 1)' "$R/tmp/results/summary.json" ||
  { cat "$T/swarm.out"; fail "summary.json does not say bit-identical to the simulator for every run"; }
echo "live_package_test: apt-get installed fdpe ${VERSION} on a bare Debian 12 ($(grep -c '^Setting up' "$T/apt.log") packages set up); fdpe-swarm up of $P/small.yaml: same bits as fdpe-sim"
