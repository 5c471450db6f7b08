#!/usr/bin/env bash
# Start one agent. Usage: deploy/agent.sh ID [agent flags]
# Peers on loopback by default; a client of $ROUTER_EP (and/or with the credentials in
# $ZENOH_CONFIG_DIR/agent-ID.json5) when set: see env.sh.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 ID [agent flags]" >&2; exit 2; }
source "$(dirname "$0")/env.sh"
id="$1"; shift
[[ "$id" =~ ^[0-9]+$ ]] || { echo "$0: robot id must be a number, got '$id'" >&2; exit 2; }
zenoh_flags "agent-$id"
if peer_mode; then
  ZFLAGS+=(--listen "tcp/${HOST}:$((AGENT_PORT_BASE + id))" --connect "$WORLDSIM_EP" --connect "$COORD_EP")
fi
exec "$NASHTEAM" agent --id "$id" --world "$WORLD" --team "$TEAM" "${ZFLAGS[@]}" "$@"
