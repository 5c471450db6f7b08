#!/usr/bin/env bash
# Start worldsim. Usage: deploy/worldsim.sh [worldsim flags, e.g. --robots 3 --rtf 1]
# Peers on loopback by default; a client of $ROUTER_EP / $ZENOH_CONFIG_DIR when set (env.sh).
set -euo pipefail
source "$(dirname "$0")/env.sh"
zenoh_flags worldsim
if peer_mode; then ZFLAGS+=(--listen "tcp/${HOST}:${WORLDSIM_PORT}"); fi
exec "$NASHTEAM" worldsim --world "$WORLD" --team "$TEAM" "${ZFLAGS[@]}" "$@"
