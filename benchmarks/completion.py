"""Physical completion sweep: does every team finish, with the outcome the world allows?

Run `python benchmarks/completion.py` (the full sweep: offices `nashteam worldgen --rooms
{6, 12, 20} --seed {1..4} --robots K`, K in {2, 4, 6, 8}, plus the paper office with 3
robots; every run `nashteam run WORLD --timeout 300`, real processes, one team at a time)
or `--quick` (3 worlds); `--rooms`, `--seeds`, `--teams` and `--sim-seed` sweep other
offices than these (worlds the project was not tuned on; written as completion-custom.*),
and `--same-sector` (the team starts in one room, overflowing into the nearest sectors
when it is full), `--back-door P` (the probability of a door into the room behind, worldgen's
default 0.2), `--planner`, `--rtf` (worldsim paced, not in lockstep) and `--body ros2` take
the sweep beyond the default offices and runs, and `--layout grid|chain|comb|hall` beyond
offices (worldgen --layout: other shapes of the same size; the paper office stays as it is;
`--repeats` keeps its own world, planner and lockstep), and `--corridor W` narrows (or
widens) the generated offices' corridors (worldgen --corridor).
Per run it records the physical outcome (status and unreachable
set from the coordinator's summary), the simulated completion time, stages, failed stages
and wall time, and compares them with the expected outcome: the logical simulator
(`plan --mode event`) on the world with worldsim's true door states (the doors its seed
draws closed are taken out; an operator's view, never given to the agents), whose
makespan at the robots' maximum speed is the logical time.

`--repeats` also runs one world three times, the last one with a CPU hog on the other
core, and checks that the stage digests in the three stage logs are identical.

Writes benchmarks/results/completion.md, completion.json and completion.png (unless
--no-write).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.core.logsim import simulate  # noqa: E402
from shared.core.worldfile import load_world  # noqa: E402
from shared.core.worldgen import LAYOUTS  # noqa: E402
from shared.wire.stagelog import replay  # noqa: E402
from worldsim.physics import draw_doors  # noqa: E402

OUT = ROOT / "benchmarks" / "results"
ROOMS = (6, 12, 20)
SEEDS = (1, 2, 3, 4)
TEAMS = (2, 4, 6, 8)
QUICK = (("gen", 6, 1, 4), ("gen", 12, 2, 6), ("paper", 0, 0, 3))
MAX_SPEED = 0.5  # m/s, the agent's default (agent --max-speed)
NASHTEAM = [sys.executable, "-m", "shared.cli"]


@dataclasses.dataclass
class Cell:
    world: str
    rooms: int
    seed: int
    robots: int
    expected: str = ""
    expected_unreachable: tuple[str, ...] = ()
    logical_s: float = 0.0
    status: str = ""
    unreachable: tuple[str, ...] = ()
    sim_s: float = 0.0
    stages: int = 0
    failed: int = 0
    wall_s: float = 0.0
    timed_out: bool = False
    digests: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return (self.status, tuple(sorted(self.unreachable))) == (
            self.expected, tuple(sorted(self.expected_unreachable)))

    @property
    def ratio(self) -> float | None:
        if self.status != "complete" or self.logical_s <= 0:
            return None
        return self.sim_s / self.logical_s


def make_world(kind: str, rooms: int, seed: int, robots: int, folder: Path,
               same_sector: bool = False, back_door: float | None = None,
               layout: str = "office", corridor: float | None = None) -> Path | None:
    """The world file of a cell (None when worldgen cannot place K robots)."""
    if kind == "paper":
        return Path("paper-office")
    flags, tag = ["--layout", layout], ""
    if same_sector:
        flags, tag = flags + ["--same-sector"], "-ss"
    if back_door is not None:
        flags, tag = flags + ["--back-door", f"{back_door:g}"], tag + f"-bd{back_door:g}"
    if corridor is not None:
        flags, tag = flags + ["--corridor", f"{corridor:g}"], tag + f"-cw{corridor:g}"
    out = folder / f"{layout}-{rooms}r-s{seed}-k{robots}{tag}.json"
    res = subprocess.run([*NASHTEAM, "worldgen", "--rooms", str(rooms), "--seed", str(seed),
                          "--robots", str(robots), *flags, "-o", str(out)], capture_output=True,
                         text=True, cwd=ROOT)
    return out if res.returncode == 0 else None


def expected_outcome(world_arg: str, robots: int, sim_seed: int,
                     planner: str = "game") -> tuple[str, tuple, float]:
    """(status, unreachable, logical seconds) of `planner`'s logical run on the true doors."""
    world = load_world(world_arg)
    truth = draw_doors(world, sim_seed)
    open_world = dataclasses.replace(world, doors=tuple(d for d in world.doors if truth[d.id]))
    run = simulate(open_world, "event", planner=planner,
                   robots=tuple(r.id for r in world.robots[:robots]))
    return run.status, tuple(run.unreachable), run.makespan / MAX_SPEED


def run_cell(cell: Cell, world_arg: str, sim_seed: int, timeout: float, folder: Path,
             planner: str = "game", run_flags: tuple[str, ...] = ()) -> Cell:
    run_dir = folder / f"run-{Path(world_arg).stem}-k{cell.robots}-{time.time_ns()}"
    t0 = time.monotonic()
    res = subprocess.run([*NASHTEAM, "run", world_arg, "--robots", str(cell.robots),
                          "--seed", str(sim_seed), "--timeout", str(timeout), "--quiet",
                          "--no-record", "--no-report", "--run-dir", str(run_dir),
                          "--planner", planner, *run_flags],
                         capture_output=True, text=True, cwd=ROOT, timeout=timeout + 120)
    cell.wall_s = time.monotonic() - t0
    cell.timed_out = "did not end within" in res.stderr
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    cell.status = summary.get("status", "no-summary")
    cell.unreachable = tuple(summary.get("unreachable", ()))
    cell.sim_s = float(summary.get("sim_time", 0.0))
    cell.stages = int(summary.get("stages", 0))
    cell.failed = int(summary.get("reasons", {}).get("failed", 0))
    cell.digests = tuple(r["digest"] for r in replay(run_dir / "stages.log").records
                         if r.get("type") == "stage")
    return cell


def cells(args) -> list[tuple[str, int, int, int]]:
    if args.quick:
        return list(QUICK)
    out = [("gen", r, s, k) for r in args.rooms for s in args.seeds for k in args.teams]
    return out + ([("paper", 0, 0, 3)] if args.paper else [])


def sweep(args) -> list[Cell]:
    results = []
    with tempfile.TemporaryDirectory(prefix="completion-") as tmp:
        folder = Path(tmp)
        for kind, rooms, seed, k in cells(args):
            path = make_world(kind, rooms, seed, k, folder, args.same_sector, args.back_door,
                              args.layout, args.corridor)
            if path is None:
                print(f"skip rooms={rooms} seed={seed} K={k}: worldgen cannot place {k} robots",
                      flush=True)
                continue
            status, unreach, logical = expected_outcome(str(path), k, args.sim_seed,
                                                        args.planner)
            cell = Cell(str(path.name if kind == "gen" else path), rooms, seed, k, status,
                        unreach, logical)
            run_cell(cell, str(path), args.sim_seed, args.timeout, folder, args.planner,
                     _run_flags(args))
            results.append(cell)
            print(_row(cell), flush=True)
    return results


def _run_flags(args) -> tuple[str, ...]:
    """`nashteam run` flags of the sweep beyond world, team, seed and planner."""
    return ((("--rtf", f"{args.rtf:g}") if args.rtf is not None else ())
            + (("--body", args.body) if args.body != "worldsim" else ()))


def _hog(stop) -> None:  # a busy loop on the other core
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def repeats(args) -> dict:
    """Three runs of one world (the last with a CPU hog): identical stage digests?"""
    kind, rooms, seed, k = ("gen", 12, 1, 6)
    with tempfile.TemporaryDirectory(prefix="completion-rep-") as tmp:
        folder = Path(tmp)
        path = make_world(kind, rooms, seed, k, folder)
        status, unreach, logical = expected_outcome(str(path), k, args.sim_seed)
        runs = []
        for i in range(3):
            hog = None
            if i == 2:
                stop = multiprocessing.Event()
                hog = multiprocessing.Process(target=_hog, args=(stop,), daemon=True)
                hog.start()
            try:
                cell = run_cell(Cell(path.name, rooms, seed, k, status, unreach, logical),
                                str(path), args.sim_seed, args.timeout, folder)
            finally:
                if hog is not None:
                    stop.set()
                    hog.join(5)
            runs.append(cell)
            print(f"repeat {i + 1}{' (CPU hog)' if hog else ''}: " + _row(cell), flush=True)
    same = len({c.digests for c in runs}) == 1 and bool(runs[0].digests)
    return {"world": path.name, "robots": k, "runs": [dataclasses.asdict(c) for c in runs],
            "identical": same, "stages": [len(c.digests) for c in runs]}


def _row(c: Cell) -> str:
    ratio = f"{c.ratio:.2f}" if c.ratio is not None else "-"
    exp = c.expected + (f" {','.join(c.expected_unreachable)}" if c.expected_unreachable else "")
    got = c.status + (f" {','.join(c.unreachable)}" if c.unreachable else "")
    return (f"{c.world:28} K={c.robots}  expected {exp:24} got {got:24} "
            f"{'OK ' if c.ok else 'BAD'} sim {c.sim_s:6.1f} s  logical {c.logical_s:6.1f} s  "
            f"ratio {ratio:>5}  stages {c.stages:4d}  failed {c.failed:3d}  "
            f"wall {c.wall_s:5.1f} s{'  TIMEOUT' if c.timed_out else ''}")


def report(results: list[Cell], rep: dict | None, args) -> str:
    ok = sum(c.ok for c in results)
    ratios = [c.ratio for c in results if c.ratio is not None]
    med = f"{statistics.median(ratios):.2f}" if ratios else "- (none completed)"
    timeouts = sum(c.timed_out for c in results)
    lines = [
        "# Physical completion sweep",
        "",
        f"Command: `{' '.join(['python', 'benchmarks/completion.py', *sys.argv[1:]])}`"
        f" (worldsim seed {args.sim_seed}, "
        f"`nashteam run --timeout {args.timeout:g}`), {platform.node()} "
        f"({os.cpu_count()} cores), {time.strftime('%Y-%m-%d')}.",
        "",
        f"- outcome equals the expected outcome: **{ok} of {len(results)}** "
        f"(target: all)",
        f"- runs ended by the wall timeout: **{timeouts}** (target 0)",
        f"- median physical / logical completion time over {len(ratios)} completed runs: "
        f"**{med}** (target <= 1.5)",
    ]
    if rep is not None:
        lines.append(f"- three repeats of {rep['world']} with {rep['robots']} robots, the third "
                     f"under a CPU hog: stage digests identical: **{rep['identical']}** "
                     f"(stages {rep['stages']})")
    lines += ["", "| world | K | expected | physical | ok | sim s | logical s | ratio | stages "
              "| failed | wall s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in results:
        lines.append(
            f"| {c.world} | {c.robots} | {c.expected} {' '.join(c.expected_unreachable)} | "
            f"{c.status} {' '.join(c.unreachable)}{' (timeout)' if c.timed_out else ''} | "
            f"{'yes' if c.ok else '**no**'} | {c.sim_s:.1f} | {c.logical_s:.1f} | "
            f"{'-' if c.ratio is None else f'{c.ratio:.2f}'} | {c.stages} | {c.failed} | "
            f"{c.wall_s:.1f} |")
    return "\n".join(lines) + "\n"


def plot(results: list[Cell], path: Path) -> None:
    with contextlib.suppress(ImportError):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        teams = sorted({c.robots for c in results})
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        for rooms in sorted({c.rooms for c in results}):
            sub = [c for c in results if c.rooms == rooms]
            label = "paper office" if rooms == 0 else f"{rooms} rooms"
            ks = [k for k in teams if any(c.robots == k for c in sub)]
            a1.plot(ks, [100 * statistics.mean(c.ok for c in sub if c.robots == k) for k in ks],
                    "o-", label=label)
            rs = [(k, [c.ratio for c in sub if c.robots == k and c.ratio is not None]) for k in ks]
            rs = [(k, statistics.median(v)) for k, v in rs if v]
            if rs:
                a2.plot(*zip(*rs), "o-", label=label)
        a1.set(xlabel="robots", ylabel="runs with the expected outcome (%)", ylim=(0, 105))
        a2.axhline(1.5, color="grey", ls="--", lw=1)
        a2.set(xlabel="robots", ylabel="median physical / logical time")
        for a in (a1, a2):
            a.legend()
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(path, dpi=90)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="a 3-world subset (--rooms, --seeds, --teams do not apply)")
    p.add_argument("--repeats", action="store_true", help="also the three-repeat digest check")
    p.add_argument("--timeout", type=float, default=300.0)
    p.add_argument("--sim-seed", type=int, default=0, help="worldsim seed (doors, furniture)")
    p.add_argument("--rooms", type=int, nargs="+", default=ROOMS, help="office sizes")
    p.add_argument("--seeds", type=int, nargs="+", default=SEEDS, help="worldgen seeds")
    p.add_argument("--teams", type=int, nargs="+", default=TEAMS, help="team sizes")
    p.add_argument("--no-paper", dest="paper", action="store_false",
                   help="leave the paper office out")
    p.add_argument("--same-sector", action="store_true",
                   help="generated offices with the robots starting in one room (worldgen "
                        "--same-sector: the nearest sectors when it is full)")
    p.add_argument("--back-door", type=float, default=None, metavar="P",
                   help="generated offices' back-door probability (worldgen --back-door, "
                        "default 0.2)")
    p.add_argument("--layout", default="office", choices=LAYOUTS,
                   help="generated worlds' shape (worldgen --layout)")
    p.add_argument("--corridor", type=float, default=None, metavar="W",
                   help="generated offices' corridor width in m (worldgen --corridor, default 2)")
    p.add_argument("--planner", default="game", help="the planner of every run")
    p.add_argument("--rtf", type=float, default=None,
                   help="pace worldsim at this real-time factor instead of lockstep")
    p.add_argument("--body", choices=("worldsim", "ros2"), default="worldsim")
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args()
    if args.back_door is not None and not 0.0 <= args.back_door <= 1.0:
        p.error(f"--back-door {args.back_door:g}: a probability is in [0, 1]")
    for flag, v in (("--back-door", args.back_door), ("--corridor", args.corridor)):
        if v is not None and args.layout != "office":
            p.error(f"{flag} applies to the office layout only, not --layout {args.layout}")
    results = sweep(args)
    rep = repeats(args) if args.repeats else None
    text = report(results, rep, args)
    print(text)
    if not args.no_write:
        OUT.mkdir(parents=True, exist_ok=True)
        custom = (tuple(args.rooms), tuple(args.seeds), tuple(args.teams), args.paper,
                  args.sim_seed, args.same_sector, args.back_door, args.layout, args.planner,
                  _run_flags(args), args.corridor) != (ROOMS, SEEDS, TEAMS, True, 0, False, None,
                                                       "office", "game", (), None)
        name = "completion-quick" if args.quick else (
            "completion-custom" if custom else "completion")  # the default sweep's files stay
        (OUT / f"{name}.md").write_text(text)
        (OUT / f"{name}.json").write_text(json.dumps(
            {"cells": [dataclasses.asdict(c) | {"ok": c.ok, "ratio": c.ratio} for c in results],
             "repeats": rep}, indent=1, default=list))
        plot(results, OUT / f"{name}.png")
    bad = [c for c in results if not c.ok or c.timed_out]
    return 1 if bad or (rep is not None and not rep["identical"]) else 0


if __name__ == "__main__":
    sys.exit(main())
