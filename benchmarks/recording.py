"""Recording overhead: `nashteam run` with and without run.mcap, side by side.

Runs the whole team (`shared.tools.launch.run_team`, lockstep, reports off) `--reps`
times in each mode, the modes interleaved so both see the same load on the box. For
each run it takes:

- wall time: run_team from start to its return (start-up, the run, stopping, closing
  run.mcap when recording);
- stage latency: from the coordinator's `STAGE e.n` line to the last member agent's
  `ACT stage=e.n` line (each agent prints it right after it has planned the stage and
  published its status), both timed as the launcher reads the lines from the children's
  pipes, so the pipe delay is in both modes alike;
- the launcher's own CPU time (where the recorder and the derived channels run) and the
  children's;
- when recording: the file size, raw records, derived messages and what was not kept.

    python benchmarks/recording.py [--world paper-office] [--reps 5] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import statistics
import tempfile
import threading
import time
from pathlib import Path

from shared.core.worldfile import load_world
from shared.tools.launch import TeamRun, run_team


class _Lines:
    """Timestamps STAGE and ACT lines as the launcher reads them."""

    def __init__(self):
        self.stage: dict[str, float] = {}
        self.members: dict[str, set[int]] = {}
        self.act: dict[str, dict[int, float]] = {}
        self._lock = threading.Lock()

    def __call__(self, name: str, line: str) -> None:
        t = time.monotonic()
        parts = line.split()
        if not parts:
            return
        f = dict(p.split("=", 1) for p in parts[1:] if "=" in p)
        with self._lock:
            if name == "coordinator" and parts[0] == "STAGE":
                self.stage.setdefault(parts[1], t)
                self.members[parts[1]] = {int(m) for m in f.get("members", "").split(",") if m}
            elif parts[0] == "ACT" and "stage" in f and f.get("robot", "").isdigit():
                self.act.setdefault(f["stage"], {}).setdefault(int(f["robot"]), t)

    def latencies_ms(self) -> list[float]:
        out = []
        for sid, t0 in self.stage.items():
            acts = self.act.get(sid, {})
            if self.members.get(sid) and self.members[sid] <= set(acts):
                out.append((max(acts[r] for r in self.members[sid]) - t0) * 1000.0)
        return out


def _one(world: str, record: bool, folder: Path) -> dict:
    lines = _Lines()
    cfg = TeamRun(world_arg=world, world=load_world(world), robots=tuple(
        r.id for r in load_world(world).robots), run_dir=folder, quiet=True, record=record,
        report=False)
    me0, ch0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    with contextlib.redirect_stdout(io.StringIO()):
        code = run_team(cfg, on_line=lines)
    wall = time.monotonic() - t0
    me1, ch1 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    summary = json.loads((folder / "summary.json").read_text())
    row = {"record": record, "code": code, "status": summary.get("status"),
           "stages": summary.get("stages"), "wall_s": wall, "lat_ms": lines.latencies_ms(),
           "cpu_launcher_s": me1.ru_utime + me1.ru_stime - me0.ru_utime - me0.ru_stime,
           "cpu_children_s": ch1.ru_utime + ch1.ru_stime - ch0.ru_utime - ch0.ru_stime}
    if record:
        from shared.wire.recording import counts

        c = counts(folder / "run.mcap")
        row.update(mcap_bytes=(folder / "run.mcap").stat().st_size, records=int(c["records"]),
                   derived=int(c["derived"]), not_kept=int(c["dropped_total"]))
    return row


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))] if xs else float("nan")


def _table(rows: list[dict], world: str, reps: int) -> str:
    out = [f"## recording.py ({world}, lockstep, {reps} runs per mode, interleaved)", "",
           "| | runs complete | wall s (median, min-max) | stage latency p50 ms | p90 ms | "
           "max ms | launcher CPU s | children CPU s |", "|---|---|---|---|---|---|---|---|"]
    for record in (False, True):
        rs = [r for r in rows if r["record"] == record]
        lat = [x for r in rs for x in r["lat_ms"]]
        walls = [r["wall_s"] for r in rs]
        out.append(
            f"| {'run.mcap' if record else '--no-record'} | "
            f"{sum(r['status'] == 'complete' for r in rs)}/{len(rs)} | "
            f"{statistics.median(walls):.2f} ({min(walls):.2f}-{max(walls):.2f}) | "
            f"{_pct(lat, 0.5):.1f} | {_pct(lat, 0.9):.1f} | {max(lat, default=float('nan')):.1f} | "
            f"{statistics.median(r['cpu_launcher_s'] for r in rs):.2f} | "
            f"{statistics.median(r['cpu_children_s'] for r in rs):.2f} |")
    rec = [r for r in rows if r["record"]]
    if rec:
        out += ["", f"run.mcap: {statistics.median(r['mcap_bytes'] for r in rec) / 1e6:.2f} MB, "
                    f"{statistics.median(r['records'] for r in rec):.0f} raw records, "
                    f"{statistics.median(r['derived'] for r in rec):.0f} derived messages "
                    f"(medians); not kept: {sum(r['not_kept'] for r in rec)} in all runs; "
                    f"{sum(len(r['lat_ms']) for r in rec)} stages timed."]
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="paper-office")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="nashteam-bench-rec-") as tmp:
        for i in range(args.reps):
            for record in ((False, True) if i % 2 == 0 else (True, False)):
                rows.append(_one(args.world, record, Path(tmp) / f"{i}-{int(record)}"))
                r = rows[-1]
                print(f"rep {i + 1} {'record' if record else 'no-record'}: {r['status']}, "
                      f"wall {r['wall_s']:.2f} s, {len(r['lat_ms'])} stages, latency p50 "
                      f"{_pct(r['lat_ms'], 0.5):.1f} ms", flush=True)
    text = _table(rows, args.world, args.reps)
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
