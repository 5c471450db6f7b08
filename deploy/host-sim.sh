#!/usr/bin/env bash
# The worldsim + coordinator host: start both (clients of $ROUTER_EP, or with the
# credentials in $ZENOH_CONFIG_DIR), wait until the coordinator ends the run, then stop
# worldsim. Usage: ROUTER_EP=tcp/10.0.0.1:7447 deploy/host-sim.sh [coordinator flags]
#   ROBOTS       robots expected (default: all of the world's)
#   WORLDSIM_FLAGS  extra worldsim flags, e.g. "--rtf 1" (default: lockstep)
# SIGINT/SIGTERM stop both. Exit status: the coordinator's.
set -euo pipefail
here="$(dirname "$0")"
source "$here/env.sh"
robots=(); [ -n "${ROBOTS:-}" ] && robots=(--robots "$ROBOTS")
read -r -a wflags <<< "${WORLDSIM_FLAGS:-}"
"$here/worldsim.sh" "${robots[@]}" "${wflags[@]}" & ws=$!
co=""
stop() { kill -INT "$ws" ${co:+"$co"} 2>/dev/null || true; }
trap 'stop; wait; exit 130' INT TERM
"$here/coordinator.sh" "${robots[@]}" "$@" & co=$!
rc=0; wait "$co" || rc=$?
kill -INT "$ws" 2>/dev/null || true
wait "$ws" || true
exit "$rc"
