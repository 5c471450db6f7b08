#!/usr/bin/env bash
# Start the coordinator. Usage: deploy/coordinator.sh --robots N [coordinator flags]
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec "$NASHTEAM" coordinator --world "$WORLD" --team "$TEAM" \
  --listen "tcp/${HOST}:${COORD_PORT}" --connect "$WORLDSIM_EP" "$@"
