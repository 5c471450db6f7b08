#!/usr/bin/env bash
# Start the Zenoh router (the router host). Usage: deploy/router.sh [router flags]
#   ROUTER_CONFIG (or $ZENOH_CONFIG_DIR/router.json5) is its config: auth, ACL, TLS;
#   ROUTER_LISTEN its endpoint (default: the config's, else tcp/$HOST:$ROUTER_PORT).
#   On several machines listen on the LAN address, e.g. ROUTER_LISTEN=tcp/10.0.0.1:7447.
set -euo pipefail
source "$(dirname "$0")/env.sh"
config="${ROUTER_CONFIG:-}"
if [ -z "$config" ] && [ -n "$ZENOH_CONFIG_DIR" ]; then config="$ZENOH_CONFIG_DIR/router.json5"; fi
flags=()
if [ -n "$config" ]; then flags+=(--config "$config"); fi
listen="${ROUTER_LISTEN:-}"
if [ -z "$listen" ] && [ -z "$config" ]; then listen="tcp/${HOST}:${ROUTER_PORT}"; fi
if [ -n "$listen" ]; then flags+=(--listen "$listen"); fi
if [ -n "$LEASE_MS" ]; then flags+=(--lease-ms "$LEASE_MS"); fi
exec "$NASHTEAM" router "${flags[@]}" "$@"
