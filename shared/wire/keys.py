"""Every Zenoh key expression of the system, built here and nowhere else.

Tree (team names and ids are `[a-z0-9_-]`):

    nashteam/<team>/stage                        coordinator -> all    stage input, whole
    nashteam/<team>/agent/<id>/status            agent -> all          stage, vertex, action, digests
    nashteam/<team>/agent/<id>/event             agent -> coordinator  done | failed, stage, vertex
    nashteam/<team>/agent/<id>/beat              agent -> coordinator  presence beat (auth.Presence)
    nashteam/<team>/beat/coordinator             coordinator -> agents presence beat
    nashteam/<team>/world/robot/<id>/pose        worldsim -> all       t, x, y, theta, vertex
    nashteam/<team>/world/robot/<id>/scan        worldsim -> agent     t, tick, 8 ranges
    nashteam/<team>/world/robot/<id>/cmd         agent -> worldsim     tick, v, omega
    nashteam/<team>/world/door/<door>            worldsim -> all       open | closed
    nashteam/<team>/world/control/<verb>         operator -> worldsim  door open/close, pause
    nashteam/<team>/alive/<role>[/<id>][/<proof>] liveliness tokens (proof: shared.wire.auth)
    nashteam/<team>/end                          coordinator -> all    the run's end and summary
    (worldsim --ros2's pacing keys sit beside each robot's ROS topics: shared.wire.ros2.sim_key)
    queryables: nashteam/<team>/state, nashteam/<team>/agent/<id>/state,
                nashteam/<team>/world/state
"""

from __future__ import annotations

import re

__all__ = [
    "ROOT", "ID_RE", "check_id", "team_root", "team_all", "stage", "end", "status", "event",
    "agent_state", "state", "world_state", "pose", "scan", "cmd", "held", "door", "control",
    "alive", "all_status", "all_events", "all_poses", "all_scans", "all_cmds", "all_doors",
    "all_control", "all_alive", "all_agent_states", "parse_robot", "parse_door", "parse_alive",
    "parse_alive_proof", "Classifier", "alive_any", "protocol", "all_protocols",
    "parse_protocol", "beat", "all_agent_beats",
]

ROOT = "nashteam"
ID_RE = re.compile(r"[a-z0-9_-]{1,64}")
PROOF_RE = re.compile(r"[0-9a-f-]{1,4096}")  # a nonce and one tag per reader (auth)


def check_id(x: str | int, what: str = "id") -> str:
    """A key chunk, validated: [a-z0-9_-]{1,64}."""
    s = str(x)
    if not ID_RE.fullmatch(s):
        raise ValueError(f"{what} {s!r} is not 1-64 of [a-z0-9_-]")
    return s


def team_root(team: str) -> str:
    return f"{ROOT}/{check_id(team, 'team')}"


def team_all(team: str) -> str:
    return f"{team_root(team)}/**"


def stage(team: str) -> str:
    return f"{team_root(team)}/stage"


def end(team: str) -> str:
    return f"{team_root(team)}/end"


def status(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/agent/{check_id(robot, 'robot')}/status"


def event(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/agent/{check_id(robot, 'robot')}/event"


def beat(team: str, role: str, robot: int | str | None = None) -> str:
    """A member's presence beats: agents' beside their other keys, the coordinator's own."""
    if role == "agent":
        return f"{team_root(team)}/agent/{check_id(robot, 'robot')}/beat"
    return f"{team_root(team)}/beat/{check_id(role, 'role')}"


def all_agent_beats(team: str) -> str:
    return f"{team_root(team)}/agent/*/beat"


def agent_state(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/agent/{check_id(robot, 'robot')}/state"


def state(team: str) -> str:
    return f"{team_root(team)}/state"


def world_state(team: str) -> str:
    return f"{team_root(team)}/world/state"


def pose(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/world/robot/{check_id(robot, 'robot')}/pose"


def scan(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/world/robot/{check_id(robot, 'robot')}/scan"


def cmd(team: str, robot: int | str) -> str:
    return f"{team_root(team)}/world/robot/{check_id(robot, 'robot')}/cmd"


def held(team: str) -> str:
    """worldsim's `Held`: who holds the current tick (lockstep)."""
    return f"{team_root(team)}/world/held"


def door(team: str, door_id: str) -> str:
    return f"{team_root(team)}/world/door/{check_id(door_id, 'door')}"


def control(team: str, verb: str) -> str:
    return f"{team_root(team)}/world/control/{check_id(verb, 'verb')}"


def alive(team: str, role: str, ident: int | str | None = None, proof: str | None = None) -> str:
    """A liveliness token's key; `proof` (a keyring's token proof) is its last chunk."""
    base = f"{team_root(team)}/alive/{check_id(role, 'role')}"
    key = base if ident is None else f"{base}/{check_id(ident, 'id')}"
    if proof is not None and not PROOF_RE.fullmatch(proof):
        raise ValueError(f"proof {proof!r} is not 1-4096 of [0-9a-f-]")
    return key if proof is None else f"{key}/{proof}"


def alive_any(team: str, role: str) -> str:
    """The tokens of a role without an id, with or without a proof chunk."""
    return f"{alive(team, role)}/**"


def protocol(team: str, version: str, role: str, ident: int | str | None = None) -> str:
    """The liveliness token that says which protocol a member speaks (runtime.team_session)."""
    base = f"{team_root(team)}/proto/{check_id(version, 'version')}/{check_id(role, 'role')}"
    return base if ident is None else f"{base}/{check_id(ident, 'id')}"


def all_protocols(team: str) -> str:
    return f"{team_root(team)}/proto/**"


def parse_protocol(key: str) -> tuple[str, str] | None:
    """(version, member) of a protocol token nashteam/<team>/proto/<version>/<role>[/<id>]."""
    parts = str(key).split("/")
    if len(parts) < 5 or parts[0] != ROOT or parts[2] != "proto":
        return None
    return parts[3], "-".join(parts[4:])


def all_status(team: str) -> str:
    return f"{team_root(team)}/agent/*/status"


def all_events(team: str) -> str:
    return f"{team_root(team)}/agent/*/event"


def all_agent_states(team: str) -> str:
    return f"{team_root(team)}/agent/*/state"


def all_poses(team: str) -> str:
    return f"{team_root(team)}/world/robot/*/pose"


def all_scans(team: str) -> str:
    return f"{team_root(team)}/world/robot/*/scan"


def all_cmds(team: str) -> str:
    return f"{team_root(team)}/world/robot/*/cmd"


def all_doors(team: str) -> str:
    return f"{team_root(team)}/world/door/*"


def all_control(team: str) -> str:
    return f"{team_root(team)}/world/control/**"


def all_alive(team: str) -> str:
    return f"{team_root(team)}/alive/**"


def parse_robot(key: str) -> int | None:
    """The robot id in nashteam/<team>/agent/<id>/... or .../world/robot/<id>/..., else None.

    Read at fixed positions, so a team named `agent` or `robot` parses like any other."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[0] == ROOT and parts[2] == "agent":
        ident = parts[3]
    elif len(parts) >= 5 and parts[0] == ROOT and parts[2:4] == ["world", "robot"]:
        ident = parts[4]
    else:
        return None
    return int(ident) if ident.isdigit() else None


def parse_door(key: str) -> str | None:
    parts = str(key).split("/")
    if len(parts) >= 5 and parts[-2] == "door":
        return parts[-1]
    return None


_WITH_ID = ("agent",)  # roles whose tokens name an id before the proof


def parse_alive(key: str) -> tuple[str, str | None] | None:
    """(role, id) of a liveliness key nashteam/<team>/alive/<role>[/<id>][/<proof>]."""
    got = parse_alive_proof(key)
    return None if got is None else got[:2]


def parse_alive_proof(key: str) -> tuple[str, str | None, str | None] | None:
    """(role, id, proof) of a liveliness key; the key without its proof is
    `alive(team, role, id)`. Agents' tokens name an id, the others' do not."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[2] != "alive":
        return None
    role, rest = parts[3], parts[4:]
    ident = rest.pop(0) if role in _WITH_ID and rest else None
    if role not in _WITH_ID and role not in ("coordinator", "worldsim") and rest:
        ident = rest.pop(0)  # an unknown role: keep the old reading (role, id)
    return role, ident, rest[0] if rest else None


class Classifier:
    """Which message a key of `team` carries ("stage", "end", "status", "pose", "scan",
    "door", "state", "world_state", "alive"; "" for none), cached per key."""

    def __init__(self, team: str):
        import zenoh

        self._zk = zenoh.KeyExpr
        self._pats = [(zenoh.KeyExpr(k), kind) for k, kind in (
            (stage(team), "stage"), (end(team), "end"),
            (all_status(team), "status"), (all_poses(team), "pose"),
            (all_scans(team), "scan"), (all_doors(team), "door"),
            (state(team), "state"), (world_state(team), "world_state"),
            (all_alive(team), "alive"))]
        self._cache: dict[str, str] = {}

    def __call__(self, key: str) -> str:
        kind = self._cache.get(key)
        if kind is None:
            try:
                ke = self._zk(key)
                kind = next((k for p, k in self._pats if p.intersects(ke)), "")
            except Exception:  # an invalid key in a hand-made file
                kind = ""
            self._cache[key] = kind
        return kind
