#!/usr/bin/env bash
# Live systemd test: systemd as PID 1 in systemd-nspawn containers, each in a network namespace
# of this test's own, with FDPE's Debian package installed into their rootfs (dpkg -i) and
# the unit drop-ins of a 5-agent swarm written by `fdpe-swarm systemd`.
#   HOSTS=1: one container; `systemctl start fdpe-swarm.target` returns when every agent is READY.
#   HOSTS=2: two containers ("robots") joined by a bridge in a namespace of its own, the LAN DDS
#            profile, UDP between them; the units started one by one: fdpe-datagen and agents
#            0-2 on host 1, agents 3-4 on host 2. The results are collected from both.
# Then agent 1's main PID is SIGKILLed (systemd restarts it: NRestarts >= 1) and, once it is
# back, agent 3 is SIGSTOPped (only the watchdog can notice: it kills it, systemd restarts it).
# Both run under DDS-Security, each unit with its own key (LoadCredential=) and its own user
# (DynamicUser=): as agent 3's user, agent 4's key and state cannot be read. Every agent must end
# with exit 0 and `fdpe-swarm check` must find the results bit-identical to fdpe-sim. Everything the test makes (containers, namespaces, folders) is removed when it ends,
# also on failure or a signal.
# Usage: live_systemd_test.sh BUILD_DIR SOURCE_DIR [HOSTS]          (root; `make test-live`)
set -euo pipefail
BUILD=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
# take_dds_domain, wait_for, remove_tree
source "$SRC/scripts/live/lib.sh"
HOSTS=${3:-1}
case "$HOSTS" in 1 | 2) ;; *) echo "live_systemd_test: HOSTS must be 1 or 2 (got $HOSTS)" >&2; exit 2 ;; esac
[ "$(id -u)" -eq 0 ] || { echo "live_systemd_test: needs root (systemd-nspawn, ip netns)" >&2; exit 1; }
for t in systemd-nspawn nsenter ip; do
  command -v "$t" > /dev/null || { echo "live_systemd_test: $t missing: scripts/install-deps.sh --live" >&2; exit 1; }
done

NAME="fdpe-live-sd$HOSTS-$$"
T=$(mktemp -d "/tmp/$NAME.XXXXXX")
NSPAWN=()  # systemd-nspawn PID per host (1-based)
LEADER=()  # the container's init PID per host
host_of() { if [ "$HOSTS" = 2 ] && [ "$1" -ge 3 ]; then echo 2; else echo 1; fi; }
in_h() { local h=$1; shift; nsenter -t "${LEADER[$h]}" -a "$@"; }
log() { echo "live_systemd_test: $(date +%T) $*"; }
fail() {
  echo "live_systemd_test: FAILED: $*" >&2
  local h
  for h in "${!LEADER[@]}"; do
    echo "---- host $h: units" >&2; in_h "$h" systemctl list-units --all 'fdpe-*' --no-pager >&2 || true
    echo "---- host $h: journal (last 40 lines)" >&2; in_h "$h" journalctl --no-pager -n 40 -o short-monotonic >&2 || true
    echo "---- host $h: journald" >&2; in_h "$h" systemctl status systemd-journald --no-pager -n 3 >&2 || true
  done
  exit 1
}
cleanup() {
  set +e
  local h
  for h in "${!NSPAWN[@]}"; do
    kill -0 "${NSPAWN[$h]}" 2> /dev/null || continue
    [ -n "${LEADER[$h]:-}" ] && timeout 20 nsenter -t "${LEADER[$h]}" -a systemctl poweroff > /dev/null 2>&1
  done
  for h in "${!NSPAWN[@]}"; do
    for _ in $(seq 100); do kill -0 "${NSPAWN[$h]}" 2> /dev/null || break; sleep 0.2; done
    kill -KILL "${NSPAWN[$h]}" 2> /dev/null
    wait "${NSPAWN[$h]}" 2> /dev/null
  done
  for ns in "$NAME-h1" "$NAME-h2" "$NAME-sw"; do ip netns del "$ns" 2> /dev/null; done
  rm -rf --one-file-system "$T"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

# ---- the rootfs: the cached nspawn base plus this build, installed -------------------------
bash "$SRC/scripts/live/nspawn-rootfs.sh" "$BUILD/live" > "$T/rootfs.log" 2>&1 || { cat "$T/rootfs.log"; fail "rootfs build"; }
R="$T/rootfs"
cp -a "$BUILD/live/nspawn" "$R"
# FDPE as its Debian package (scripts/package.sh), installed with dpkg into the machine's rootfs:
# the nspawn base has every dependency, and the postinst runs systemd-sysusers there.
bash "$SRC/scripts/package.sh" "$BUILD" "$T/pkg" > "$T/package.log" 2>&1 || { cat "$T/package.log"; fail "scripts/package.sh"; }
cp "$T"/pkg/fdpe_*_amd64.deb "$R/tmp/fdpe.deb"
chroot "$R" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin dpkg -i /tmp/fdpe.deb > "$T/install.log" 2>&1 ||
  { cat "$T/install.log"; fail "dpkg -i fdpe.deb in the rootfs"; }
rm -f "$R/tmp/fdpe.deb"
chroot "$R" getent passwd fdpe > /dev/null || fail "the package's postinst did not create the user fdpe"

# A DDS domain no other test on this host holds (the containers have their own network anyway).
take_dds_domain || fail "no free DDS test domain in 100..219"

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
# DDS-Security: certificates from an offline CA that stays outside the rootfs; each unit gets its
# key as a credential (fdpe-swarm systemd writes LoadCredential=).
echo "  security: /etc/fdpe/security" >> "$R/etc/fdpe/swarm.yaml"
# Two hosts talk over their eth0: the profile with UDP on every interface, unicast discovery.
[ "$HOSTS" = 2 ] && printf '  participant_profile: fdpe_participant_lan\n  peers: [10.77.0.1, 10.77.0.2]\n' >> "$R/etc/fdpe/swarm.yaml"
"$BUILD/services/swarm/fdpe-swarm" certs "$R/etc/fdpe/swarm.yaml" "$R/etc/fdpe/security" --ca "$T/ca" > /dev/null ||
  fail "fdpe-swarm certs"
[ -z "$(find "$R" -xdev -name '*ca.key.pem')" ] || fail "a CA key is inside the rootfs"
grep -q "^  agents: 5$" "$R/etc/fdpe/swarm.yaml" && grep -q "^  domain: $DOMAIN$" "$R/etc/fdpe/swarm.yaml" ||
  fail "config/small.yaml changed shape: cannot edit agents/domain"
"$BUILD/services/swarm/fdpe-swarm" systemd "$R/etc/fdpe/swarm.yaml" "$R/etc/systemd/system" \
  --config-path /etc/fdpe/swarm.yaml > /dev/null || fail "fdpe-swarm systemd"
grep -q "^WatchdogSec=3$" "$R/etc/systemd/system/fdpe-agent@.service.d/50-fdpe-swarm.conf" || fail "unexpected WatchdogSec"
grep -qxF "LoadCredential=fdpe-key:/etc/fdpe/security/agent-%i/key.pem" "$R/etc/systemd/system/fdpe-agent@.service.d/50-fdpe-swarm.conf" ||
  fail "no LoadCredential of the agent's key in the drop-in"

# ---- the hosts' network: loopback only (1 host), or a bridge in a namespace of its own (2) ------
for h in $(seq "$HOSTS"); do
  ip netns add "$NAME-h$h"
  ip -n "$NAME-h$h" link set lo up
done
if [ "$HOSTS" = 2 ]; then
  ip netns add "$NAME-sw"
  ip -n "$NAME-sw" link add br0 type bridge
  ip -n "$NAME-sw" link set br0 up
  for h in 1 2; do
    ip link add eth0 netns "$NAME-h$h" type veth peer name "p$h" netns "$NAME-sw"
    ip -n "$NAME-sw" link set "p$h" master br0 up
    ip -n "$NAME-h$h" addr add "10.77.0.$h/24" dev eth0
    ip -n "$NAME-h$h" link set eth0 up
    ip -n "$NAME-h$h" route add 224.0.0.0/4 dev eth0  # multicast: there is no default route
  done
fi

# ---- boot ----------------------------------------------------------------------------------------
for h in $(seq "$HOSTS"); do
  systemd-nspawn -D "$R" --machine="$NAME-h$h" --hostname="$NAME-h$h" --bind-ro=/dev/null:/etc/hostname \
    --boot --register=no --keep-unit --console=read-only --volatile=overlay \
    --network-namespace-path="/run/netns/$NAME-h$h" > "$T/nspawn-$h.log" 2>&1 &
  NSPAWN[$h]=$!
done
for h in $(seq "$HOSTS"); do
  for _ in $(seq 150); do
    # The container's init: the child of systemd-nspawn that runs systemd (not a transient helper).
    LEADER[$h]=$(pgrep -P "${NSPAWN[$h]}" -x systemd | head -1 || true)
    [ -n "${LEADER[$h]}" ] && [ -e "/proc/${LEADER[$h]}/ns/pid" ] && break
    kill -0 "${NSPAWN[$h]}" 2> /dev/null || { cat "$T/nspawn-$h.log"; unset "LEADER[$h]"; fail "systemd-nspawn of host $h exited"; }
    sleep 0.2
  done
  [ -n "${LEADER[$h]}" ] || { unset "LEADER[$h]"; fail "no init in host $h after 30 s"; }
  booted=""
  for _ in $(seq 60); do  # "Failed to connect to bus" right after start: retry
    booted=$(in_h "$h" systemctl is-system-running --wait 2> /dev/null || true)
    case "$booted" in running | degraded) break ;; esac
    sleep 0.5
  done
  case "$booted" in running | degraded) ;; *) cat "$T/nspawn-$h.log" >&2; fail "host $h did not boot: '$booted'" ;; esac
  in_h "$h" id fdpe > /dev/null || fail "systemd-sysusers did not create the user fdpe on host $h (lib/sysusers.d/fdpe.conf)"
  # The installed units and this swarm's drop-ins verify without a word on stderr.
  v=$(in_h "$h" systemd-analyze verify --man=no fdpe-agent@1.service fdpe-datagen.service fdpe-swarm.target 2>&1 || true)
  [ -z "$v" ] || fail "systemd-analyze verify on host $h: $v"
  log "host $h ($NAME-h$h) booted ($booted)"
done
log "$HOSTS host(s), DDS domain $DOMAIN"

prop() { in_h "$(host_of "$1")" systemctl show -p "$2" --value "fdpe-agent@$1"; }
epoch_of() { prop "$1" StatusText | sed -n 's/.*(\([0-9]\)\/3), epoch \([0-9]*\).*/\1 \2/p'; }
restarted() { [ "$(prop "$1" NRestarts)" -gt "${2:-0}" ]; }  # restarted K [BEFORE]: more restarts than BEFORE
past() {  # past K RUN EPOCH: agent K's status is at or past (run, epoch)
  local re; re=$(epoch_of "$1"); [ -n "$re" ] || return 1
  set -- $re "$2" "$3"
  [ "$1" -gt "$3" ] || { [ "$1" -eq "$3" ] && [ "$2" -ge "$4" ]; }
}
all_active() {
  local k
  for k in 0 1 2 3 4; do [ "$(prop "$k" ActiveState)" = active ] || return 1; done
}

# ---- start -----------------------------------------------------------------------------------------
start_s=$SECONDS
if [ "$HOSTS" = 1 ]; then
  # Returns when every unit is READY (data in, every neighbour matched).
  timeout 300 nsenter -t "${LEADER[1]}" -a systemctl start fdpe-swarm.target || fail "systemctl start fdpe-swarm.target"
  log "fdpe-swarm.target started: every agent READY after $((SECONDS - start_s)) s"
  all_active || fail "an agent is not active after the target started"
else
  # One by one, as on robots: each host's agents wait for their neighbours on the other host.
  in_h 1 systemctl start --no-block fdpe-datagen.service fdpe-agent@0 fdpe-agent@1 fdpe-agent@2
  in_h 2 systemctl start --no-block fdpe-agent@3 fdpe-agent@4
  wait_for 300 "every agent READY on both hosts" all_active
  log "units started on both hosts: every agent READY after $((SECONDS - start_s)) s"
fi

# ---- isolation: two agents on one host cannot read each other's key or state ------------------
# As agent 3's own (dynamic) user, in its own mount namespace: its credential and its state are
# readable (so the probe works), agent 4's key, credential and state are not, and no CA key is on
# the host.
H34=$(host_of 3)
PID3=$(prop 3 MainPID)
UID3=$(in_h "$H34" stat -c %u "/proc/$PID3")
UID4=$(in_h "$H34" stat -c %u "/proc/$(prop 4 MainPID)")
[ "$UID3" != 0 ] && [ "$UID3" != "$UID4" ] || fail "agents 3 and 4 do not run as users of their own (uids $UID3, $UID4)"
# In agent 3's own view: its mount namespace (where systemd shows it its state), its user.
as3() { in_h "$H34" nsenter -t "$PID3" -m setpriv --reuid="$UID3" --regid="$UID3" --clear-groups "$@" > /dev/null 2>&1; }
as3 cat /run/credentials/fdpe-agent@3.service/fdpe-key || fail "agent 3 cannot read its own key credential"
as3 ls /var/lib/fdpe/agent-3/ || fail "agent 3 cannot read its own state"
for f in /etc/fdpe/security/agent-4/key.pem /run/credentials/fdpe-agent@4.service/fdpe-key; do
  if as3 cat "$f"; then fail "agent 3's user can read $f"; fi
done
if as3 ls /var/lib/fdpe/agent-4/ || as3 ls /var/lib/private/fdpe/agent-4/; then fail "agent 3's user can list agent 4's state"; fi
[ -z "$(in_h "$H34" find / -xdev -name '*ca.key.pem' 2> /dev/null)" ] || fail "a CA key is on host $H34"
log "isolation: agent 3 (uid $UID3) reads its own key and state, not agent 4's, and no CA key is on host $H34"

# ---- kill -9 of agent 1's main PID ------------------------------------------------------------
wait_for 120 "agent 1 in run 1 epoch 100" past 1 1 100
PID1=$(prop 1 MainPID)
BEFORE1=$(prop 1 NRestarts)
log "SIGKILL fdpe-agent@1 (main PID $PID1 in host $(host_of 1)) at $(epoch_of 1)"
in_h "$(host_of 1)" kill -KILL "$PID1"
wait_for 60 "systemd restarting fdpe-agent@1" restarted 1 "$BEFORE1"
wait_for 120 "fdpe-agent@1 computing again" past 1 1 150
log "fdpe-agent@1 restarted (NRestarts=$(prop 1 NRestarts)) and at $(epoch_of 1)"

# ---- SIGSTOP of agent 3: only the watchdog can notice -----------------------------------------
wait_for 120 "agent 3 in run 2 epoch 50" past 3 2 50
PID3=$(prop 3 MainPID)
BEFORE3=$(prop 3 NRestarts)
log "SIGSTOP fdpe-agent@3 (main PID $PID3 in host $(host_of 3)) at $(epoch_of 3)"
in_h "$(host_of 3)" kill -STOP "$PID3"
# A stopped process cannot exit, and no other timer applies to a running unit: a restart is the
# watchdog's doing. The journal says so too ("Watchdog timeout"), but that line is only reported:
# once, on a fresh machine, the container's journal came back empty (journald there is not what
# this test checks).
wait_for 60 "the watchdog restarting fdpe-agent@3" restarted 3 "$BEFORE3"
by_watchdog() { in_h "$(host_of 3)" journalctl -u fdpe-agent@3 --no-pager -o cat | grep -F "Watchdog timeout" > /dev/null; }  # not -q: see live_compose_test.sh
seen=0
for _ in $(seq 30); do by_watchdog && { seen=1; break; }; sleep 0.3; done  # journald may lag a little
if [ "$seen" = 1 ]; then
  log "fdpe-agent@3 killed by its watchdog (journal: Watchdog timeout) and restarted (NRestarts=$(prop 3 NRestarts))"
else
  log "fdpe-agent@3 restarted (NRestarts=$(prop 3 NRestarts)) while stopped; no 'Watchdog timeout' in the journal:"
  in_h "$(host_of 3)" systemctl status systemd-journald --no-pager -n 5 || true
fi

# ---- the end: every agent exits 0, and the bits are the simulator's -----------------------------
all_inactive() {
  local k
  for k in 0 1 2 3 4; do [ "$(prop "$k" ActiveState)" = inactive ] || return 1; done
}
wait_for 600 "every agent to finish" all_inactive
# A unit that ended well may be unloaded (garbage-collected) and then shows default properties:
# read each agent's exit from its own last agent_end line in the journal instead. (A failed
# unit stays loaded and "failed", so all_inactive never holds for it.)
last_exit() { in_h "$(host_of "$1")" journalctl -u "fdpe-agent@$1" --no-pager -o cat | grep '"event":"agent_end"' | tail -1 |
  sed -n 's/.*"exit_code":\([0-9]*\).*/\1/p'; }
for k in 0 1 2 3 4; do
  [ "$(last_exit "$k")" = 0 ] || fail "fdpe-agent@$k: its last agent_end says exit code '$(last_exit "$k")'"
done
[ "$(in_h 1 systemctl show -p ActiveState --value fdpe-datagen)" = active ] || fail "fdpe-datagen (--serve) is not running any more"
# Each agent wrote its own results folder; `fdpe-swarm check` gathers them into a report folder.
in_h 1 mkdir -p /root/report/agents
if [ "$HOSTS" = 2 ]; then  # the operator collects host 2's results files on host 1
  for k in 3 4; do
    in_h 2 cat "/var/lib/fdpe/agent-$k/results/agents/agent-$k.json" > "$T/agent-$k.json" || fail "no results of agent $k on host 2"
    in_h 1 sh -c "cat > /root/report/agents/agent-$k.json" < "$T/agent-$k.json"
  done
fi
in_h 1 sh -c 'exec /usr/bin/fdpe-swarm check /etc/fdpe/swarm.yaml /root/report /var/lib/fdpe/agent-*/results' > "$T/check.txt" 2>&1 ||
  { cat "$T/check.txt"; fail "fdpe-swarm check"; }
cat "$T/check.txt"
[ "$(grep -cE '^  (fast_diffusion|gtd2|alg2) .* yes$' "$T/check.txt")" = 3 ] || fail "not bit-identical for all three runs"
echo "$((SECONDS - start_s)) s from start to check"
log "ok"
