"""`nashteam report FILE --out DIR`: the reports of a run from its recording (or run folder).

FILE is an MCAP recording (`nashteam record`, or a run folder's run.mcap) or a `nashteam run`
folder. Writes operators.md, operators.csv, summary.md, report.json and trajectories.png
(see `shared.tools.report`) into DIR and prints the operator table and the summary's head.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from shared.errors import UsageError

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording file or a `nashteam run` folder")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where to write the reports (default: a folder FILE.report, or the run folder)")
    p.add_argument("--world", default=None,
                   help="world name or file (default: the one the recording names)")
    p.add_argument("--json", action="store_true", help="print report.json instead of text")


def run(args: argparse.Namespace) -> int:
    import json

    from shared.wire.recording import RecordingError
    from shared.tools.report import load, write_reports

    src = Path(args.file)
    if not src.exists():
        raise UsageError(f"{src}: no such file or folder")
    out = Path(args.out) if args.out else (src if src.is_dir() else src.with_suffix(".report"))
    try:
        data = load(src, args.world)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    if args.world and data.world is None:
        raise UsageError(f"world {args.world!r} could not be loaded")
    written, notes = write_reports(data, out)
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    if args.json:
        print(json.dumps(rep, indent=1, sort_keys=True))
        return 0
    for w in data.warnings + notes:
        print(f"note: {w}")
    print((out / "operators.md").read_text(encoding="utf-8"), end="")
    print(f"status {rep['status']}, {rep['stages']} stages, simulated time {rep['sim_time']:.2f} s, "
          f"visited {rep['visited']}/{rep['goal']}, redundant entries {rep['redundant_entries']}")
    for r, v in rep["robots_summary"].items():
        print(f"robot {r}: distance {v['distance']:.2f} m, energy {v['energy']:.2f}, "
              f"path {v['path_length']:.2f} m, plan {v['plan_ms_mean']:.2f} ms mean")
    print("written: " + ", ".join(str(p) for p in written))
    return 0
