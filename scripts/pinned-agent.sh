#!/bin/sh
# fdpe-agent pinned to one CPU, for benchmarks: agent K runs on CPU K mod (the CPUs it may use),
# with every thread it starts (Fast DDS's included). The diagnostic rows of `make bench-lockstep`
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
cpus=$(nproc)
exec taskset -c "$((id % cpus))" "$bin" "$@"
