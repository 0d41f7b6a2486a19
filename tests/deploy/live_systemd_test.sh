#!/usr/bin/env bash
# Live systemd test: systemd as PID 1 in a systemd-nspawn container, in a network namespace of
# this test's own, with FDPE installed into its rootfs (`cmake --install`, prefix /usr) and the
# units of a 5-agent swarm written by `fdpe-swarm systemd`. `systemctl start fdpe-swarm.target`
# returns when every agent is READY; then agent 1's main PID is SIGKILLed (systemd restarts it:
# NRestarts >= 1) and, once it is back, agent 3 is SIGSTOPped (the watchdog kills it, systemd
# restarts it). Every agent must end with exit 0 and `fdpe-swarm check` must find the results
# bit-identical to fdpe-sim. Everything the test makes (container, namespace, folders) is removed
# when it ends, also on failure or a signal.
# Usage: live_systemd_test.sh BUILD_DIR SOURCE_DIR          (root; `make test-live`)
set -euo pipefail
BUILD=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
[ "$(id -u)" -eq 0 ] || { echo "live_systemd_test: needs root (systemd-nspawn, ip netns)" >&2; exit 1; }
for t in systemd-nspawn nsenter ip; do
  command -v "$t" > /dev/null || { echo "live_systemd_test: $t missing: scripts/install-deps.sh --live" >&2; exit 1; }
done

NAME="fdpe-live-sd-$$"
T=$(mktemp -d "/tmp/$NAME.XXXXXX")
NSPAWN_PID=""
log() { echo "live_systemd_test: $(date +%T) $*"; }
fail() {
  echo "live_systemd_test: FAILED: $*" >&2
  if [ -n "$NSPAWN_PID" ] && [ -n "${LEADER:-}" ]; then
    echo "---- units" >&2; in_c systemctl list-units --all 'fdpe-*' --no-pager >&2 || true
    echo "---- journal (last 60 lines)" >&2; in_c journalctl --no-pager -n 60 -o short-monotonic >&2 || true
  fi
  exit 1
}
cleanup() {
  set +e
  if [ -n "$NSPAWN_PID" ] && kill -0 "$NSPAWN_PID" 2> /dev/null; then
    [ -n "${LEADER:-}" ] && timeout 20 nsenter -t "$LEADER" -a systemctl poweroff > /dev/null 2>&1
    for _ in $(seq 100); do kill -0 "$NSPAWN_PID" 2> /dev/null || break; sleep 0.2; done
    kill -KILL "$NSPAWN_PID" 2> /dev/null
    wait "$NSPAWN_PID" 2> /dev/null
  fi
  ip netns del "$NAME" 2> /dev/null
  rm -rf --one-file-system "$T"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

# ---- the rootfs: the cached nspawn base plus this build, installed -------------------------
bash "$SRC/scripts/live/nspawn-rootfs.sh" "$BUILD/live" > "$T/rootfs.log" 2>&1 || { cat "$T/rootfs.log"; fail "rootfs build"; }
R="$T/rootfs"
cp -a "$BUILD/live/nspawn" "$R"
DESTDIR="$R" cmake --install "$BUILD" --prefix /usr > "$T/install.log" 2>&1 || { cat "$T/install.log"; fail "cmake --install into the rootfs"; }

# A DDS domain no other test on this host holds (the container has its own network anyway).
DOMAIN=""
for d in $(seq 100 219); do
  exec {lockfd}> "/tmp/fdpe-dds-domain-$d.lock"
  if flock -n "$lockfd"; then DOMAIN=$d; break; fi
  exec {lockfd}>&-
done
[ -n "$DOMAIN" ] || fail "no free DDS test domain"

# The swarm: config/small.yaml with 5 agents, all three runs.
sed -e "s/^  agents: .*/  agents: 5/" -e "s/^  epochs: .*/  epochs: 400/" -e "s/^  run_id: .*/  run_id: live-systemd/" \
    -e "s/^  domain: .*/  domain: $DOMAIN/" -e "s|^  dir: .*|  dir: /var/lib/fdpe/results\n  plot: false|" \
    "$SRC/config/small.yaml" > "$R/etc/fdpe/swarm.yaml"
cat >> "$R/etc/fdpe/swarm.yaml" << 'EOF'
  start_timeout_s: 60
  iteration_timeout_s: 9       # WatchdogSec = 3 (fdpe-swarm systemd): the SIGSTOP is seen in 3 s
  rejoin_timeout_s: 40
  liveliness_lease_s: 3
EOF
grep -q "^  agents: 5$" "$R/etc/fdpe/swarm.yaml" && grep -q "^  domain: $DOMAIN$" "$R/etc/fdpe/swarm.yaml" ||
  fail "config/small.yaml changed shape: cannot edit agents/domain"
"$BUILD/services/swarm/fdpe-swarm" systemd "$R/etc/fdpe/swarm.yaml" "$R/etc/systemd/system" \
  --config-path /etc/fdpe/swarm.yaml > /dev/null || fail "fdpe-swarm systemd"
grep -q "^WatchdogSec=3$" "$R/etc/systemd/system/fdpe-agent@.service.d/50-fdpe-swarm.conf" || fail "unexpected WatchdogSec"

# ---- boot -----------------------------------------------------------------------------------
ip netns add "$NAME"
ip -n "$NAME" link set lo up
systemd-nspawn -D "$R" --machine="$NAME" --hostname="$NAME" --bind-ro=/dev/null:/etc/hostname \
  --boot --register=no --keep-unit --console=read-only --network-namespace-path="/run/netns/$NAME" \
  > "$T/nspawn.log" 2>&1 &
NSPAWN_PID=$!
LEADER=""
for _ in $(seq 150); do
  # The container's init: the child of systemd-nspawn that runs systemd (not a transient helper).
  LEADER=$(pgrep -P "$NSPAWN_PID" -x systemd | head -1 || true)
  [ -n "$LEADER" ] && [ -e "/proc/$LEADER/ns/pid" ] && break
  kill -0 "$NSPAWN_PID" 2> /dev/null || { cat "$T/nspawn.log"; fail "systemd-nspawn exited"; }
  sleep 0.2
done
[ -n "$LEADER" ] || fail "no container init after 30 s"
in_c() { nsenter -t "$LEADER" -a "$@"; }
booted=""
for _ in $(seq 60); do  # "Failed to connect to bus" right after start: retry
  booted=$(in_c systemctl is-system-running --wait 2> /dev/null || true)
  case "$booted" in running | degraded) break ;; esac
  sleep 0.5
done
case "$booted" in running | degraded) ;; *) cat "$T/nspawn.log" >&2; fail "the container did not boot: '$booted'" ;; esac
log "container $NAME booted ($booted), DDS domain $DOMAIN"
in_c id fdpe > /dev/null || fail "systemd-sysusers did not create the user fdpe (lib/sysusers.d/fdpe.conf)"

prop() { in_c systemctl show -p "$2" --value "$1"; }
wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...: polls the condition (0.3 s apart)
  local limit=$1 what=$2; shift 2
  local end=$((SECONDS + limit))
  until "$@"; do
    [ $SECONDS -lt $end ] || fail "waited ${limit} s for: $what"
    sleep 0.3
  done
}
epoch_of() { prop "fdpe-agent@$1" StatusText | sed -n 's/.*(\([0-9]\)\/3), epoch \([0-9]*\).*/\1 \2/p'; }
restarted() { [ "$(prop "fdpe-agent@$1" NRestarts)" -ge 1 ]; }
past() {  # past K RUN EPOCH: agent K's status is at or past (run, epoch)
  local re; re=$(epoch_of "$1"); [ -n "$re" ] || return 1
  set -- $re "$2" "$3"
  [ "$1" -gt "$3" ] || { [ "$1" -eq "$3" ] && [ "$2" -ge "$4" ]; }
}

# ---- start: returns when every unit is READY ------------------------------------------------
start_s=$SECONDS
timeout 300 nsenter -t "$LEADER" -a systemctl start fdpe-swarm.target || fail "systemctl start fdpe-swarm.target"
log "fdpe-swarm.target started: every agent READY after $((SECONDS - start_s)) s"
for k in 0 1 2 3 4; do
  [ "$(prop "fdpe-agent@$k" ActiveState)" = active ] || fail "fdpe-agent@$k is not active after the target started"
done

# ---- kill -9 of agent 1's main PID ------------------------------------------------------------
wait_for 120 "agent 1 in run 1 epoch 100" past 1 1 100
PID1=$(prop fdpe-agent@1 MainPID)
log "SIGKILL fdpe-agent@1 (main PID $PID1 in the container) at $(epoch_of 1)"
in_c kill -KILL "$PID1"
wait_for 60 "systemd restarting fdpe-agent@1" restarted 1
wait_for 120 "fdpe-agent@1 computing again" past 1 1 150
log "fdpe-agent@1 restarted (NRestarts=$(prop fdpe-agent@1 NRestarts)) and at $(epoch_of 1)"

# ---- SIGSTOP of agent 3: only the watchdog can notice -----------------------------------------
wait_for 120 "agent 3 in run 2 epoch 50" past 3 2 50
PID3=$(prop fdpe-agent@3 MainPID)
log "SIGSTOP fdpe-agent@3 (main PID $PID3) at $(epoch_of 3)"
in_c kill -STOP "$PID3"
wait_for 60 "the watchdog restarting fdpe-agent@3" restarted 3
by_watchdog() { in_c journalctl -u fdpe-agent@3 --no-pager -o cat | grep -q "Watchdog timeout"; }
wait_for 20 "journal: fdpe-agent@3 restarted by its watchdog (Watchdog timeout)" by_watchdog
log "fdpe-agent@3 killed by its watchdog and restarted (NRestarts=$(prop fdpe-agent@3 NRestarts))"

# ---- the end: every agent exits 0, and the bits are the simulator's -----------------------------
done_ok() {
  local k
  for k in 0 1 2 3 4; do
    [ "$(prop "fdpe-agent@$k" ActiveState)" = inactive ] || return 1
  done
}
wait_for 600 "every agent to finish" done_ok
for k in 0 1 2 3 4; do
  [ "$(prop "fdpe-agent@$k" Result)" = success ] && [ "$(prop "fdpe-agent@$k" ExecMainStatus)" = 0 ] ||
    fail "fdpe-agent@$k ended with result $(prop "fdpe-agent@$k" Result), status $(prop "fdpe-agent@$k" ExecMainStatus)"
done
[ "$(prop fdpe-datagen ActiveState)" = active ] || fail "fdpe-datagen (--serve) is not running any more"
in_c /usr/bin/fdpe-swarm check /etc/fdpe/swarm.yaml /var/lib/fdpe/results > "$T/check.txt" 2>&1 ||
  { cat "$T/check.txt"; fail "fdpe-swarm check"; }
cat "$T/check.txt"
[ "$(grep -cE '^  (fast_diffusion|gtd2|alg2) .* yes$' "$T/check.txt")" = 3 ] || fail "not bit-identical for all three runs"
echo "NRestarts: agent 1 $(prop fdpe-agent@1 NRestarts), agent 3 $(prop fdpe-agent@3 NRestarts); $((SECONDS - start_s)) s from start to check"
log "ok"
