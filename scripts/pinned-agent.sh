#!/bin/sh
# fdpe-agent pinned to one CPU, for benchmarks: agent K runs on the (K mod n)-th of the n CPUs
# it may use, with every thread it starts (Fast DDS's included). The diagnostic rows of `make bench-lockstep`
# (docs/benchmarks.md) run a swarm through it, beside a ping-pong pinned the same way, so that
# what FDPE adds to a bare Fast DDS round is seen apart from where the scheduler puts the threads.
#
#   FDPE_PINNED_AGENT_BIN=build/services/agent/fdpe-agent \
#     fdpe-swarm up config.yaml --agent-bin scripts/pinned-agent.sh
#
# fdpe-swarm starts its agents as `<agent-bin> --id K ...`.
set -eu
bin=${FDPE_PINNED_AGENT_BIN:?"pinned-agent.sh: set FDPE_PINNED_AGENT_BIN to the fdpe-agent to run"}
id=""
prev=""
for a in "$@"; do
  if [ "$prev" = "--id" ]; then id=$a; fi
  prev=$a
done
case "$id" in
  ''|*[!0-9]*) echo "pinned-agent.sh: no --id K among the arguments" >&2; exit 2 ;;
esac
# The CPUs this process may use (a container may allow 2-3 only), as a list of their numbers.
allowed=$(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status)
cpus=""
for part in $(echo "$allowed" | tr ',' ' '); do
  case "$part" in
    *-*) i=${part%-*}; while [ "$i" -le "${part#*-}" ]; do cpus="$cpus $i"; i=$((i + 1)); done ;;
    *) cpus="$cpus $part" ;;
  esac
done
cpu=$(echo "$cpus" | awk -v k="$id" '{ print $((k % NF) + 1) }')
exec taskset -c "$cpu" "$bin" "$@"
