"""Golden decisions of the agents' replicas: stage-input and solution digests, parking
spots and the all-pairs table, recorded before the light-agents change (issue 18) and
checked after it (tests/unit/test_golden.py), so a change of imports, caching or path
routines cannot change a joint action.

Each case is a logical run (shared.core.logsim, event mode: robots replan from where
they stand) planned by an agent's replica (`Planner(world, bodies=True)`), so its stage
inputs are the ones agents see. Per stage: the input's digest, the solution digest and
a digest of the parking spots (agent.parking) of the robots that wait.

    python -m tests.golden > tests/data/golden_agents.json   # record (only on purpose)

Re-recorded twice on purpose, for the two `route` cases only: when the stages that bring
nothing new began to carry each member's route (`Member.route`), and when every member in
the middle of an operator began to carry it (`Member.doing`). Their input and solution
digests changed on exactly the stages that carry them; their joint actions (labels),
parking spots and every other case stayed the same, checked side by side before recording.
"""

from __future__ import annotations

import hashlib
import json
import sys

from agent.parking import park_spots
from shared.core.logsim import simulate
from shared.core.planners import DONE, UNREACHABLE, Planner
from shared.core.worldfile import load_world
from shared.core.worldgen import generate

# (world, planner, max stages): the paper office with every planner an agent may run
# that is cheap enough here, generated offices with the default planner and the route one
CASES = [
    ("paper-office", "game", None), ("paper-office", "game-time", None),
    ("paper-office", "greedy", None), ("paper-office", "uncoordinated", None),
    ("paper-office", "lookahead", None), ("paper-office", "route", None),
    ("gen-12-1-4", "game", None), ("gen-12-2-6", "game", None),
    ("gen-20-3-8", "game", None), ("gen-30-1-10", "game", 40),
    ("gen-12-1-4", "route", None), ("gen-20-3-8", "game-time", None),
]


def world_of(name: str):
    if not name.startswith("gen-"):
        return load_world(name)
    rooms, seed, robots = (int(x) for x in name.split("-")[1:])
    return generate(rooms=rooms, seed=seed, robots=robots)


class _Recorder(Planner):
    """The agent's replica, remembering every plan's digests and parking spots."""

    def __init__(self, world):
        super().__init__(world, bodies=True)
        self.rows: list[list[str]] = []

    def plan(self, stage):
        p = super().plan(stage)
        acts = p.actions if p.status not in (DONE, UNREACHABLE) else ()
        spots = park_spots(self.model(), stage, acts) if acts else {}  # as agent.node does
        park = hashlib.sha256(repr(sorted(spots.items())).encode()).hexdigest()[:16]
        self.rows.append([stage.digest(), p.solution_digest, park])
        return p


def dist_digest(planner: Planner) -> str:
    d = planner.model().dist_array  # the pure-Python table's rows, as recorded (int64)
    return hashlib.sha256(str(d.dtype).encode() + d.tobytes()).hexdigest()[:16]


def run_case(world_name: str, planner: str, cap: int | None) -> dict:
    world = world_of(world_name)
    rec = _Recorder(world)
    run = simulate(world, "event", rec, name=planner, max_stages=cap)
    return {"world": world_name, "planner": planner, "cap": cap, "status": run.status,
            "dist": dist_digest(rec), "stages": rec.rows}


def main() -> None:
    json.dump([run_case(*c) for c in CASES], sys.stdout, indent=0)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
