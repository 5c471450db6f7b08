#!/usr/bin/env bash
# Start worldsim. Usage: deploy/worldsim.sh [worldsim flags, e.g. --robots 3 --rtf 1]
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec "$NASHTEAM" worldsim --world "$WORLD" --team "$TEAM" --listen "tcp/${HOST}:${WORLDSIM_PORT}" "$@"
