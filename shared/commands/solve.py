"""`nashteam solve WORLD [STAGE_FILE]`: solve one stage input, print digests and the joint action.

STAGE_FILE holds a stage input's canonical bytes (`StageInput.encode()`); without it (or
with `--initial`) the world's first stage is solved. `--write FILE` saves the stage input
it solved, so another process can be given exactly the same bytes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from shared.core.planners import Planner, PlanError
from shared.core.solvers import SOLVERS
from shared.core.stage import StageInput
from shared.core.worldfile import load_world

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", help="bundled world name or world file path")
    p.add_argument("stage_file", nargs="?", help="a stage input file (canonical msgpack bytes)")
    p.add_argument("--solver", choices=sorted(SOLVERS), default="exact")
    p.add_argument("--write", metavar="FILE", help="also write the stage input solved to FILE")
    p.add_argument("--bodies", action="store_true",
                   help="plan as the agents do: robots are bodies, one at a time through a door")


def run(args: argparse.Namespace) -> int:
    from shared.errors import UsageError

    world = load_world(args.world)
    if args.stage_file:
        try:
            data = Path(args.stage_file).read_bytes()
        except OSError as e:
            raise UsageError(f"cannot read stage file {args.stage_file}: {e.strerror}") from None
        try:
            stage = StageInput.decode(data)
        except ValueError as e:
            raise UsageError(f"{args.stage_file}: {e}") from None
    else:
        stage = StageInput.initial(world)
    if args.write:
        Path(args.write).write_bytes(stage.encode())
    try:
        plan = Planner(world, args.solver, bodies=args.bodies).plan(stage)
    except PlanError as e:
        raise UsageError(str(e)) from None
    print(json.dumps({
        "stage": [stage.epoch, stage.stage],
        "input_digest": stage.digest(),
        "solution_digest": plan.solution_digest,
        "status": plan.status,
        "actions": dict(zip((str(r) for r in plan.robots), plan.labels)),
        "cost": plan.cost,
    }))
    return 0
