"""`nashteam plan WORLD`: play the logical simulator and print the operator table.

It exits with status 0 when every goal sector is visited, 3 when some goal sectors are
unreachable (named), 4 when the stage cap was hit, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

from shared.core.game import GAMES
from shared.core.logsim import COMPLETE, MODES, Run, simulate
from shared.core.model import ENERGY_MODES
from shared.core.planners import Planner
from shared.core.solvers import SOLVERS
from shared.core.worldfile import load_world

__all__ = ["configure", "run", "table", "run_json"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", help="bundled world name (e.g. paper-office) or a world file path")
    p.add_argument("--mode", choices=MODES, default="sync",
                   help="sync: every action completes each stage (Table 1's rows); "
                        "event: replan when the first robot finishes")
    p.add_argument("--solver", choices=sorted(SOLVERS), default="exact")
    p.add_argument("--planner", default="game", metavar="NAME",
                   help="game (the paper's, default), game-time, uncoordinated, greedy, "
                        "lookahead (H = 2) or lookahead-H, optimal (small worlds only)")
    p.add_argument("--game", choices=GAMES, default="team")
    p.add_argument("--energy", choices=ENERGY_MODES, default="physical")
    p.add_argument("--robots", type=int, default=None, metavar="N",
                   help="use only the world's first N robots")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    from shared.errors import UsageError

    world = load_world(args.world)
    ids = None
    if args.robots is not None:
        if not 1 <= args.robots <= len(world.robots):
            raise UsageError(f"--robots {args.robots}: the world has {len(world.robots)} robots")
        ids = tuple(r.id for r in world.robots[:args.robots])
    if not world.robots:
        raise UsageError(f"world {world.name!r} has no robots to plan for")
    from shared.core.planners import PlanError
    from shared.core.planners import canonical

    try:
        kind = canonical(args.planner)
    except ValueError as e:
        raise UsageError(f"--planner: {e}") from None
    planner = Planner(world, args.solver)
    try:
        result = simulate(world, args.mode, planner, robots=ids, game=args.game,
                          energy=args.energy, name=kind)
    except PlanError as e:
        raise UsageError(str(e)) from None
    if args.json:
        json.dump(run_json(result), sys.stdout, indent=1)
        print()
    else:
        print(table(result))
    return {COMPLETE: 0, "unreachable": 3}.get(result.status, 4)


def table(r: Run) -> str:
    """The operator table in the paper's notation, with stage costs and a summary."""
    lines = [f"world {r.world}, {len(r.robots)} robots, {r.mode} stages"]
    if r.mode == "sync":
        head = ["n"] + [f"Robot {i}" for i in r.robots] + ["cost I"]
        rows = [[str(s.n), *s.labels, "stall" if s.cost is None else f"{s.cost:.4f}"]
                for s in r.stages]
    else:
        seqs = r.sequences()
        depth = max((len(v) for v in seqs.values()), default=0)
        head = ["k"] + [f"Robot {i}" for i in r.robots]
        rows = [[str(k + 1)] + [seqs[i][k] if k < len(seqs[i]) else "" for i in r.robots]
                for k in range(depth)]
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines.append(fmt.format(*head))
    lines += [fmt.format(*row) for row in rows]
    lines.append(f"status: {r.status}" + (f" (unreachable: {', '.join(r.unreachable)})"
                                          if r.unreachable else ""))
    lines.append(f"stages: {len(r.stages)}, visited {len(r.visited)} sectors, "
                 f"makespan {r.makespan:.3f} m at unit speed, redundant entries {r.redundant_entries}")
    lines.append("distance: " + ", ".join(f"robot {i} {r.distance[i]:.3f} m" for i in r.robots))
    lines.append("energy:   " + ", ".join(f"robot {i} {r.energy[i]:.3f}" for i in r.robots))
    return "\n".join(lines)


def run_json(r: Run) -> dict:
    return {
        "world": r.world, "mode": r.mode, "robots": list(r.robots), "status": r.status,
        "unreachable": list(r.unreachable), "visited": list(r.visited),
        "makespan": r.makespan, "redundant_entries": r.redundant_entries,
        "distance": {str(k): v for k, v in r.distance.items()},
        "energy": {str(k): v for k, v in r.energy.items()},
        "sequences": {str(k): v for k, v in r.sequences().items()},
        "stages": [{"n": s.n, "vertices": list(s.vertices),
                    "positions": [list(p) for p in s.positions], "actions": list(s.labels),
                    "carried": list(s.carried), "cost": s.cost, "status": s.status,
                    "finishers": list(s.finishers), "visited": list(s.visited), "time": s.time}
                   for s in r.stages],
    }
