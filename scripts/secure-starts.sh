#!/usr/bin/env bash
# Start-ups of a secure swarm across hosts (docs/security.md, "Discovery under security"):
# config/hosts.yaml (10 agents, 60 epochs) with dds.security on, `fdpe-swarm up --hosts 10` N
# times in a row, each in a fresh DDS domain. A start counts when the launcher exits 0, which it
# does only when every agent ran every epoch and the swarm is bit-identical to fdpe-sim. A start
# that has not ended after 10 minutes is stopped and counted as stalled. Needs root (network
# namespaces). Prints one line per start and the tally; the logs of a failed start are kept.
#
#   scripts/secure-starts.sh BUILD_DIR [N=20] [BIN_DIR=BUILD_DIR's services]
set -u
BUILD=$(realpath "${1:?usage: secure-starts.sh BUILD_DIR [N] [BIN_DIR]}")
N=${2:-20}
SRC=$(cd "$(dirname "$0")/.." && pwd)
SWARM=${3:+$3/fdpe-swarm}; SWARM=${SWARM:-$BUILD/services/swarm/fdpe-swarm}
AGENT=${3:+$3/fdpe-agent}; AGENT=${AGENT:-$BUILD/services/agent/fdpe-agent}
DATAGEN=${3:+$3/fdpe-datagen}; DATAGEN=${DATAGEN:-$BUILD/services/datagen/fdpe-datagen}
[ "$(id -u)" = 0 ] || { echo "secure-starts: needs root (network namespaces)" >&2; exit 2; }
T=$(mktemp -d /tmp/fdpe-secure-starts.XXXXXX)
cp -r "$SRC/config/dds" "$T/"
ok=0
for i in $(seq 1 "$N"); do
  domain=$((150 + i % 80))
  sed -e "s|^  security: off|  security: certs|" -e "s|^  domain: 0 |  domain: $domain |" \
      -e "s|^  dir: results/hosts |  dir: $T/out-$i |" "$SRC/config/hosts.yaml" > "$T/swarm.yaml"
  grep -q "^  security: certs" "$T/swarm.yaml" && grep -q "^  domain: $domain " "$T/swarm.yaml" ||
    { echo "secure-starts: config/hosts.yaml changed shape" >&2; exit 1; }
  # The governance names the domain: certificates again (the CAs are reused).
  "$SWARM" certs "$T/swarm.yaml" "$T/certs" > /dev/null || exit 1
  start=$(date +%s.%N)
  timeout -s TERM -k 60 600 "$SWARM" up "$T/swarm.yaml" --hosts 10 --no-progress \
    --agent-bin "$AGENT" --datagen-bin "$DATAGEN" > "$T/up-$i.out" 2>&1
  rc=$?
  secs=$(echo "$(date +%s.%N) - $start" | bc)
  if [ "$rc" = 0 ]; then
    ok=$((ok + 1)); rm -rf "$T/out-$i" "$T/up-$i.out"
    printf 'start %2d: ok, %.1f s\n' "$i" "$secs"
  else
    printf 'start %2d: FAILED (exit %s after %.1f s; logs in %s/out-%d)\n' "$i" "$rc" "$secs" "$T" "$i"
  fi
done
echo "secure starts over --hosts 10: $ok of $N bit-identical ($(date -u +%Y-%m-%d), $(hostname))"
[ "$ok" = "$N" ] && rm -rf "$T"
[ "$ok" = "$N" ]
