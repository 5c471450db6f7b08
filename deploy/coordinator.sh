#!/usr/bin/env bash
# Start the coordinator. Usage: deploy/coordinator.sh --robots N [coordinator flags]
# Peers on loopback by default; a client of $ROUTER_EP / $ZENOH_CONFIG_DIR when set (env.sh).
set -euo pipefail
source "$(dirname "$0")/env.sh"
zenoh_flags coordinator
if peer_mode; then ZFLAGS+=(--listen "tcp/${HOST}:${COORD_PORT}" --connect "$WORLDSIM_EP"); fi
exec "$NASHTEAM" coordinator --world "$WORLD" --team "$TEAM" "${ZFLAGS[@]}" "$@"
