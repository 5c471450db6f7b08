"""Odd worlds: hand-made geometry no generator draws, each run as a real team.

Narrow corridors (0.8 to 1.2 m, doors facing each other or staggered), closets of
1.2 x 1.2 m, a row of doors 1.25 m apart, robots of 0.8 and of 0.3 m, passages of 0.9
and 1.2 m between rooms, and a 0.9 / 1.1 m passage that robots from both ends cross;
every door open (open probability 1), so the team must explore every sector, except in
the 0.8 m corridor, where every door disc leaves no room to pass it without entering it
(there the run must end by itself, naming what is left). Optionally agent 2 of each
world is SIGKILLed when the coordinator sends stage K (`--kill K`): then the run must
still end by itself (an unreachable end is right when the body closes the way).

    python benchmarks/odd_worlds.py [--only NAME ...] [--kill K] [--timeout 300]

Prints one line per world: status, unreachable set, stages, simulated and wall time.
Exit 1 when a run did not end by itself or an all-open world did not complete (without
--kill).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PARAMS = {"a": 3.0, "R": 20.0, "door_radius": 0.5, "robot_diameter": 0.55,
          "portal_clearance": 0.5}


def _doc(name, width, height, sectors, doors, links, robots, params=PARAMS) -> dict:
    return {"format": "nashteam-world", "version": 1, "name": name,
            "workspace": {"width": width, "height": height}, "parameters": params,
            "sectors": sectors, "doors": doors, "links": links, "robots": robots}


def _sec(sid, rect, kind="room") -> dict:
    return {"id": sid, "kind": kind, "rect": list(rect)}


def _door(did, centre, a, b, radius=None) -> dict:
    d = {"id": did, "centre": list(centre), "open_probability": 1.0, "sectors": [a, b]}
    return d if radius is None else d | {"radius": radius}


def _robot(rid, sector, position=None) -> dict:
    return {"id": rid, "start": sector} | ({} if position is None else {"position": position})


def corridor(name, width, rooms, starts, stagger=0.0, params=PARAMS) -> dict:
    """Rooms 3 x 3 m south (s<i>) and north (n<i>) of a corridor `width` m wide in linked
    parts (c<i>); each room's door at its middle, the north ones shifted by `stagger`."""
    north = 3.0 + width
    secs, doors, links = [], [], []
    for i in range(rooms):
        x0 = 3.0 * i
        secs += [_sec(f"s{i}", (x0, 0, x0 + 3, 3)), _sec(f"n{i}", (x0, north, x0 + 3, north + 3)),
                 _sec(f"c{i}", (x0, 3, x0 + 3, north), "corridor")]
        doors += [_door(f"ds{i}", (x0 + 1.5, 3), f"s{i}", f"c{i}"),
                  _door(f"dn{i}", (x0 + 1.5 + stagger, north), f"n{i}", f"c{i}")]
        links += [[f"c{i - 1}", f"c{i}"]] if i else []
    robots, used = [], {}
    for k, sid in enumerate(starts, 1):  # a second robot in a sector stands beside the first
        j = used[sid] = used.get(sid, -1) + 1
        x0 = 3.0 * int(sid[1:])
        if sid[0] == "c":
            pos = [x0 + 0.4 + 0.65 * j, 3 + width / 2]
        else:
            pos = [x0 + 1.5 + (0.0, 0.8, -0.8)[j], 1.5 if sid[0] == "s" else north + 1.5]
        robots.append(_robot(k, sid, pos))
    return _doc(name, 3.0 * rooms, north + 3, secs, doors, links, robots, params)


def closets() -> dict:
    """A 2 m corridor in four parts, a 1.2 x 1.2 m closet off each, two rooms with their
    doors at a corner."""
    secs, doors, links = [], [], []
    for i in range(4):
        secs += [_sec(f"c{i}", (2 * i, 2, 2 * i + 2, 4), "corridor"),
                 _sec(f"k{i}", (2 * i + 0.4, 4, 2 * i + 1.6, 5.2))]
        doors.append(_door(f"dk{i}", (2 * i + 1.0, 4), f"k{i}", f"c{i}"))
        links += [[f"c{i - 1}", f"c{i}"]] if i else []
    for j in range(2):
        secs.append(_sec(f"r{j}", (4 * j, 0, 4 * j + 4, 2)))
        doors.append(_door(f"dr{j}", (4 * j + 0.5, 2), f"r{j}", f"c{2 * j}"))
    robots = [_robot(1, "c0", [0.5, 3.0]), _robot(2, "r1", [6, 1]), _robot(3, "c3", [7.5, 3.5])]
    return _doc("closets", 8, 5.2, secs, doors, links, robots)


def door_row() -> dict:
    """Eight offices 1.25 m wide off one hall, their doors (radius 0.45) 1.25 m apart."""
    secs = [_sec("h", (0, 0, 10, 4), "corridor")]
    secs += [_sec(f"o{i}", (1.25 * i, 4, 1.25 * i + 1.25, 7)) for i in range(8)]
    doors = [_door(f"do{i}", (1.25 * i + 0.625, 4), f"o{i}", "h", 0.45) for i in range(8)]
    robots = [_robot(k + 1, "h", [1 + 2 * k, 1.5]) for k in range(4)]
    return _doc("doorrow", 10, 7, secs, doors, [], robots)


def passage(name, width, middle_room: bool) -> dict:
    """Rooms joined by passages `width` m wide (open links); with `middle_room`, one
    passage 8 m long between aa and cc with a room off its middle (door radius 0.3) and a
    room behind each end, robots at both ends."""
    h = width / 2
    if not middle_room:
        secs = [_sec("a", (0, 0, 4, 4)), _sec("p1", (4, 2 - h, 6, 2 + h), "corridor"),
                _sec("b", (6, 0, 10, 4)), _sec("p2", (10, 2 - h, 12, 2 + h), "corridor"),
                _sec("c", (12, 0, 16, 4)), _sec("q", (6, 4, 10, 7))]
        links = [["a", "p1"], ["p1", "b"], ["b", "p2"], ["p2", "c"]]
        robots = [_robot(1, "a", [1, 1]), _robot(2, "a", [1, 3]), _robot(3, "c", [15, 2])]
        return _doc(name, 16, 7, secs, [_door("dq", (8, 4), "b", "q")], links, robots)
    secs = [_sec("aa", (0, 0, 4, 4)), _sec("pp", (4, 2 - h, 12, 2 + h), "corridor"),
            _sec("cc", (12, 0, 16, 4)), _sec("xx", (6, 2 + h, 10, 5)),
            _sec("ww", (0, 4, 4, 7)), _sec("ee", (12, 4, 16, 7))]
    doors = [_door("dx", (8, 2 + h), "pp", "xx", 0.3), _door("dw", (2, 4), "aa", "ww"),
             _door("de", (14, 4), "cc", "ee")]
    robots = [_robot(1, "aa", [1, 1]), _robot(2, "aa", [3, 2]), _robot(3, "cc", [13, 2]),
              _robot(4, "cc", [15, 1])]
    return _doc(name, 16, 7, secs, doors, [["aa", "pp"], ["pp", "cc"]], robots)


def worlds() -> dict[str, dict]:
    """name -> world document; names of worlds that may end unreachable start 'closed'."""
    big = dict(PARAMS, robot_diameter=0.8)
    small = dict(PARAMS, robot_diameter=0.3, door_radius=0.25)
    return {w["name"]: w for w in (
        corridor("corridor-1.0-facing", 1.0, 5, ["s0", "n0", "s4", "n4"]),
        corridor("corridor-1.0-staggered", 1.0, 5, ["s0", "n0", "s4", "n4"], stagger=0.9),
        corridor("corridor-0.9-staggered", 0.9, 4, ["s0", "n3", "c1"], stagger=0.9),
        corridor("corridor-1.2-facing", 1.2, 6, ["s0", "s0", "n5", "s5", "c2"]),
        corridor("corridor-1.2-crowd", 1.2, 8, ["s0", "s0", "s0", "n0", "n0", "c0", "c1", "s1"]),
        corridor("closed-corridor-0.8", 0.8, 5, ["s0", "n4", "c2"], stagger=0.9),
        closets(), door_row(),
        corridor("big-robots", 2.0, 4, ["c0", "c3", "s1"], params=big),
        corridor("small-robots", 2.0, 4, ["s0", "n3", "s2", "n1", "c2"], params=small),
        passage("passage-0.9", 0.9, False), passage("passage-1.2", 1.2, False),
        passage("head-on-0.9", 0.9, True), passage("head-on-1.1", 1.1, True))}


def run(path: Path, run_dir: Path, timeout: float, kill: int | None) -> dict:
    """`nashteam run` of one world; with `kill`, agent 2 is SIGKILLed once the
    coordinator's log shows stage `kill` of the first epoch."""
    cmd = [sys.executable, "-m", "shared.cli", "run", str(path), "--timeout", str(timeout),
           "--no-record", "--no-report", "--quiet", "--run-dir", str(run_dir)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    killed = None
    try:
        log = run_dir / "logs" / "coordinator.log"
        while kill is not None and proc.poll() is None:
            if log.exists() and f"STAGE 1.{kill} " in log.read_text():
                killed = _kill_agent(proc.pid, 2)
                break
            time.sleep(0.02)
        out, _ = proc.communicate(timeout=timeout + 60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    summary = json.loads((run_dir / "summary.json").read_text())
    return {"rc": proc.returncode, "status": summary.get("status"), "killed": killed,
            "unreachable": summary.get("unreachable", []), "stages": summary.get("stages"),
            "sim_s": summary.get("sim_time"), "wall_s": time.monotonic() - t0,
            "tail": out.strip().splitlines()[-3:]}


def _kill_agent(run_pid: int, robot: int) -> int | None:
    """SIGKILL the agent process of `robot` that this run started (its child)."""
    for line in subprocess.run(["ps", "-o", "pid=,ppid=,args=", "-e"], capture_output=True,
                               text=True).stdout.splitlines():
        pid, ppid, args = line.split(None, 2)
        if int(ppid) == run_pid and f" agent --id {robot} " in f" {args} ":
            os.kill(int(pid), signal.SIGKILL)
            return int(pid)
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", metavar="NAME", help="these worlds only")
    p.add_argument("--kill", type=int, default=None, metavar="K",
                   help="SIGKILL agent 2 of every run at its stage K")
    p.add_argument("--timeout", type=float, default=300.0)
    args = p.parse_args()
    ws = worlds()
    bad = 0
    with tempfile.TemporaryDirectory(prefix="odd-worlds-") as tmp:
        for name, doc in ws.items():
            if args.only and name not in args.only:
                continue
            path = Path(tmp) / f"{name}.json"
            path.write_text(json.dumps(doc, indent=1))
            r = run(path, Path(tmp) / name, args.timeout, args.kill)
            ended = r["status"] in ("complete", "unreachable")
            ok = ended and (args.kill is not None or name.startswith("closed")
                            or r["status"] == "complete")
            bad += not ok
            print(f"{name:24s} {'ok ' if ok else 'BAD'} {r['status']:12s} "
                  f"unreachable {','.join(r['unreachable']) or '-':28s} stages {r['stages']:4} "
                  f"sim {r['sim_s'] or 0:7.1f} s  wall {r['wall_s']:6.1f} s"
                  + ("" if args.kill is None else f"  agent 2 killed at stage {args.kill}"
                     if r["killed"] else "  (the run ended before the kill)"), flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
