# Shared settings of the deploy scripts; override any of them in the environment.
#   NASHTEAM   the nashteam command (default: the repo's .venv)
#   TEAM       team name (key prefix nashteam/<team>)
#   WORLD      bundled world name or world file
#   ROBOTS     how many robots the coordinator and worldsim expect (host-sim.sh; default all)
#   LEASE_MS   transport lease of every process, ms (unset: 2000, or the config file's)
# One machine, peers on loopback (the default):
#   HOST       address every process listens on (127.0.0.1 on one machine)
#   WORLDSIM_PORT, COORD_PORT, AGENT_PORT_BASE (agent i listens on AGENT_PORT_BASE + i)
# Several machines, every process a client of one router (docs/deployment.md):
#   ROUTER_EP        where the router listens, e.g. tcp/10.0.0.1:7447 or tls/router.lab:7447;
#                    set, it makes every role `--mode client --connect $ROUTER_EP`
#   ROUTER_LISTEN    router.sh: the router's listen endpoint (default tcp/$HOST:$ROUTER_PORT,
#                    or the config file's when ROUTER_CONFIG is set)
#   ROUTER_PORT      default 7447
#   ROUTER_CONFIG    router.sh: a router config file (e.g. the secure one from make-secure.py)
#   ZENOH_CONFIG_DIR a folder from deploy/make-secure.py: each role takes its own
#                    <role>.json5 (credentials, router endpoint, TLS); ROUTER_EP still overrides
#                    the endpoint, and router.sh uses its router.json5
# Authentication of every message, in every mode (docs/deployment.md, "Keys"):
#   KEY_DIR          a folder from `nashteam keys --out DIR`: each role takes its own
#                    <role>.key (agent-<id>.key, coordinator.key, worldsim.key); unset, the
#                    processes run unauthenticated (and say so)
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
NASHTEAM="${NASHTEAM:-$here/../.venv/bin/nashteam}"
TEAM="${TEAM:-default}"
WORLD="${WORLD:-paper-office}"
HOST="${HOST:-127.0.0.1}"
WORLDSIM_HOST="${WORLDSIM_HOST:-$HOST}"
COORD_HOST="${COORD_HOST:-$HOST}"
WORLDSIM_PORT="${WORLDSIM_PORT:-7447}"
COORD_PORT="${COORD_PORT:-7448}"
AGENT_PORT_BASE="${AGENT_PORT_BASE:-7450}"
WORLDSIM_EP="tcp/${WORLDSIM_HOST}:${WORLDSIM_PORT}"
COORD_EP="tcp/${COORD_HOST}:${COORD_PORT}"
ROUTER_PORT="${ROUTER_PORT:-7447}"
ROUTER_EP="${ROUTER_EP:-}"
ZENOH_CONFIG_DIR="${ZENOH_CONFIG_DIR:-}"
LEASE_MS="${LEASE_MS:-}"
KEY_DIR="${KEY_DIR:-}"

# peer_mode: true when neither a router nor a config folder is given (loopback peers)
peer_mode() { [ -z "$ROUTER_EP" ] && [ -z "$ZENOH_CONFIG_DIR" ]; }

# zenoh_flags ROLE: the Zenoh flags of ROLE (worldsim, coordinator, agent-<id>) in the
# array ZFLAGS when going through a router; empty in peer mode (the caller adds its own)
zenoh_flags() {
  ZFLAGS=()
  if [ -n "$ZENOH_CONFIG_DIR" ]; then
    [ -f "$ZENOH_CONFIG_DIR/$1.json5" ] || {
      echo "$0: no $ZENOH_CONFIG_DIR/$1.json5 (make it with deploy/make-secure.py)" >&2; exit 2; }
    ZFLAGS+=(--zenoh-config "$ZENOH_CONFIG_DIR/$1.json5")
  fi
  if [ -n "$ROUTER_EP" ]; then ZFLAGS+=(--mode client --connect "$ROUTER_EP"); fi
  if [ -n "$LEASE_MS" ]; then ZFLAGS+=(--lease-ms "$LEASE_MS"); fi
  if [ -n "$KEY_DIR" ]; then
    [ -f "$KEY_DIR/$1.key" ] || {
      echo "$0: no $KEY_DIR/$1.key (make the team's keys with nashteam keys --out $KEY_DIR)" >&2; exit 2; }
    ZFLAGS+=(--key-file "$KEY_DIR/$1.key")
  fi
  return 0
}
