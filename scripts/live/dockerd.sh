#!/usr/bin/env bash
# Usage: scripts/live/dockerd.sh start DIR    start a private docker engine, print DOCKER_HOST=...
#        scripts/live/dockerd.sh stop DIR     stop it and remove what it left behind
#
# The engine keeps everything in DIR (data root DIR/docker, exec root DIR/exec, pidfile
# DIR/dockerd.pid, socket DIR/docker.sock, log DIR/dockerd.log) and never touches the firewall
# (--iptables=false --ip-masq=false --ip-forward=false), as in /work/shared/OPS-NOTES.md.
# Use it with:  eval "$(scripts/live/dockerd.sh start DIR | grep ^DOCKER_HOST=)"; export DOCKER_HOST
# Both commands are idempotent: start on an answering socket and stop with nothing running exit 0.
set -euo pipefail

DOCKER=/usr/bin/docker
die() { echo "dockerd.sh: $*" >&2; exit 1; }

[ $# -eq 2 ] && [ -n "$2" ] || die "usage: dockerd.sh start|stop DIR"
CMD=$1
[ "$(id -u)" -eq 0 ] || die "must run as root (dockerd)"
mkdir -p "$2" || die "cannot create dir $2"
D=$(cd "$2" && pwd)
SOCK="unix://$D/docker.sock"
PIDFILE="$D/dockerd.pid"
LOG="$D/dockerd.log"

answers() { "$DOCKER" -H "$SOCK" version >/dev/null 2>&1; }
# PID from the pidfile if that process is alive and is a dockerd, else nothing.
live_pid() {
  local pid
  [ -s "$PIDFILE" ] || return 0
  pid=$(tr -dc 0-9 < "$PIDFILE")
  [ -n "$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = dockerd ] && echo "$pid"
  return 0
}

start() {
  command -v dockerd >/dev/null || die "dockerd not installed (apt-get install docker.io)"
  [ -x "$DOCKER" ] || die "$DOCKER not found (apt-get install docker.io)"
  if answers; then
    echo "dockerd already answering on $SOCK"
    echo "DOCKER_HOST=$SOCK"
    return 0
  fi
  local pid
  pid=$(live_pid)
  if [ -z "$pid" ]; then
    rm -f "$PIDFILE"
    if pgrep -x dockerd >/dev/null; then
      echo "dockerd.sh: note: another dockerd runs on this host; both use the docker0 bridge" >&2
    fi
    setsid dockerd --iptables=false --ip-masq=false --ip-forward=false \
      --data-root "$D/docker" --exec-root "$D/exec" --pidfile "$PIDFILE" \
      -H "$SOCK" --storage-driver overlay2 > "$LOG" 2>&1 < /dev/null &
    pid=$!
  else
    echo "dockerd pid $pid already starting; waiting for $SOCK"
  fi
  local i
  for ((i = 0; i < 300; i++)); do          # 300 x 0.2 s = 60 s
    if answers; then
      echo "dockerd started (pid $pid) on $SOCK"
      echo "DOCKER_HOST=$SOCK"
      return 0
    fi
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.2
  done
  tail -n 20 "$LOG" >&2 || true
  if kill -0 "$pid" 2>/dev/null; then
    die "dockerd (pid $pid) did not answer on $SOCK within 60 s (log: $LOG)"
  fi
  die "dockerd exited before answering on $SOCK (log: $LOG)"
}

stop() {
  local pid ran=0 i
  pid=$(live_pid)
  if [ -n "$pid" ]; then
    ran=1
    kill -TERM "$pid" 2>/dev/null || true
    for ((i = 0; i < 100; i++)); do        # 100 x 0.2 s = 20 s
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.2
    done
    if kill -0 "$pid" 2>/dev/null; then
      echo "dockerd.sh: dockerd pid $pid ignored SIGTERM for 20 s; sending SIGKILL" >&2
      kill -KILL "$pid" 2>/dev/null || true
      sleep 0.5
    fi
    echo "dockerd (pid $pid) stopped"
  fi
  rm -f "$PIDFILE"
  # docker0 is shared by every dockerd that uses the default bridge: remove it only when no
  # other dockerd is left.
  if ip link show docker0 >/dev/null 2>&1; then
    if pgrep -x dockerd >/dev/null; then
      echo "dockerd.sh: another dockerd still runs; leaving docker0 in place" >&2
    else
      ip link del docker0 || die "cannot delete docker0"
      echo "removed docker0"
    fi
  fi
  local t n=0
  while read -r t; do
    [ -n "$t" ] || continue
    umount -R "$t" 2>/dev/null || umount -l "$t" || die "cannot unmount $t"
    n=$((n + 1))
  done < <(findmnt -rn -o TARGET | awk -v p="$D" 'index($0, p"/")==1' | sort -r)
  [ "$n" -eq 0 ] || echo "unmounted $n mount(s) under $D"
  [ "$ran" -eq 1 ] || echo "no dockerd was running for $D"
  return 0
}

case "$CMD" in
  start) start ;;
  stop) stop ;;
  *) die "unknown command '$CMD' (usage: dockerd.sh start|stop DIR)" ;;
esac
