#!/usr/bin/env bash
# Start one agent. Usage: deploy/agent.sh ID [agent flags]
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 ID [agent flags]" >&2; exit 2; }
source "$(dirname "$0")/env.sh"
id="$1"; shift
[[ "$id" =~ ^[0-9]+$ ]] || { echo "$0: robot id must be a number, got '$id'" >&2; exit 2; }
exec "$NASHTEAM" agent --id "$id" --world "$WORLD" --team "$TEAM" \
  --listen "tcp/${HOST}:$((AGENT_PORT_BASE + id))" --connect "$WORLDSIM_EP" --connect "$COORD_EP" "$@"
