# Shared settings of the deploy scripts; override any of them in the environment.
#   NASHTEAM   the nashteam command (default: the repo's .venv)
#   TEAM       team name (key prefix nashteam/<team>)
#   WORLD      bundled world name or world file
#   HOST       address every process listens on (127.0.0.1 on one machine)
#   WORLDSIM_PORT, COORD_PORT, AGENT_PORT_BASE (agent i listens on AGENT_PORT_BASE + i)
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
