#!/usr/bin/env bash
# docker/compose.yaml is what `fdpe-swarm compose` generates for docker/swarm-5.yaml, and
# `docker-compose config` accepts it and a file generated for the demo swarm (with the LAN
# profile): no Docker engine needed.
# Usage: compose_config_test.sh FDPE_SWARM_BIN SOURCE_DIR
set -euo pipefail
SWARM=$1
SRC=$(cd "$2" && pwd)
T=$(mktemp -d /tmp/fdpe-compose-config.XXXXXX)
trap 'rm -rf "$T"' EXIT
fail() { echo "compose_config_test: $*" >&2; exit 1; }
command -v docker-compose > /dev/null || fail "docker-compose is not installed (scripts/install-deps.sh)"

# The committed file, regenerated exactly as its header says (from docker/).
(cd "$SRC/docker" && "$SWARM" compose swarm-5.yaml --build-context ..) > "$T/compose.yaml"
diff -u "$SRC/docker/compose.yaml" "$T/compose.yaml" ||
  fail "docker/compose.yaml is not what fdpe-swarm generates: run 'make compose-file' and commit it"
(cd "$SRC/docker" && docker-compose -f compose.yaml config -q) || fail "docker-compose config refused docker/compose.yaml"

# Another swarm: the demo's ten agents over the LAN profile (a copy beside its DDS profiles).
mkdir -p "$T/cfg" && cp -r "$SRC/config/dds" "$T/cfg/"
sed 's/^  profiles: dds\/fdpe-profiles.xml.*/  profiles: dds\/fdpe-profiles.xml\n  participant_profile: fdpe_participant_lan/' \
  "$SRC/config/swarm-demo.yaml" > "$T/cfg/demo.yaml"
grep -q "participant_profile: fdpe_participant_lan" "$T/cfg/demo.yaml" || fail "config/swarm-demo.yaml has no dds.profiles line to edit"
# Containers talk over a bridge: with dds.security unset, compose is refused with one line.
if "$SWARM" compose "$T/cfg/demo.yaml" > /dev/null 2> "$T/err"; then fail "compose without a security decision"; fi
[ "$(wc -l < "$T/err")" = 1 ] && grep -q "dds.security is not set" "$T/err" || fail "unexpected refusal: $(cat "$T/err")"
echo "  security: off" >> "$T/cfg/demo.yaml"
if "$SWARM" compose "$T/cfg/demo.yaml" -o "$T/demo/compose.yaml" 2> "$T/err"; then fail "wrote into a missing folder"; fi
grep -q "cannot write $T/demo/compose.yaml" "$T/err" || fail "unexpected error: $(cat "$T/err")"
mkdir -p "$T/demo"
"$SWARM" compose "$T/cfg/demo.yaml" -o "$T/demo/compose.yaml"
grep -qF -- '- "../cfg/demo.yaml:/etc/fdpe/swarm.yaml:ro"' "$T/demo/compose.yaml" || fail "the config is not mounted from ../cfg/demo.yaml"
(cd "$T/demo" && docker-compose -f compose.yaml config -q) || fail "docker-compose config refused the demo's compose file"
[ "$(cd "$T/demo" && docker-compose -f compose.yaml config --services | grep -c '^agent-')" = 10 ] ||
  fail "the demo's compose file does not have 10 agent services"
# The loopback-only demo preset is refused, naming the field.
if "$SWARM" compose "$SRC/config/swarm-demo.yaml" > /dev/null 2> "$T/err"; then fail "the loopback profile was accepted"; fi
grep -q "dds.participant_profile fdpe_participant " "$T/err" || fail "unexpected error: $(cat "$T/err")"
echo "compose_config_test: ok"
