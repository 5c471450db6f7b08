#!/usr/bin/env bash
# An agent host: start the agents with the given robot ids (clients of $ROUTER_EP, or
# with the credentials in $ZENOH_CONFIG_DIR/agent-<id>.json5) and wait for them all;
# they exit on the run's end. Usage: ROUTER_EP=tcp/10.0.0.1:7447 deploy/host-agents.sh 1 2
# SIGINT/SIGTERM stop them. Exit status: 0 if every agent exited 0.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 ID [ID ...]" >&2; exit 2; }
here="$(dirname "$0")"
pids=()
trap 'kill -INT "${pids[@]}" 2>/dev/null || true; wait; exit 130' INT TERM
for id in "$@"; do "$here/agent.sh" "$id" --quiet & pids+=($!); done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
exit "$rc"
