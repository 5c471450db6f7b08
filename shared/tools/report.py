"""The reports of a run: operator table, summary and a Fig. 5-style trajectory figure.

A run is read into `RunData` either from a recording alone (`load_recording`) or from a
`nashteam run` folder (`load_run_dir`: the coordinator's stage log and the launcher's
statuses.jsonl for stages and operators, the folder's run.mcap for trajectories, doors
and furniture). `compute(data)` turns it into one plain dict (report.json), and
`write_reports` writes into a folder:

- `operators.md`, `operators.csv`: each robot's operator sequence in the paper's
  notation (Table 1; an action carried on over several stages counted once);
- `summary.md`, `report.json`: status, stages (reason, tick, simulated time, visited),
  simulated time, per robot distance and energy (the agent's odometry), path length (the
  poses), redundant sector entries (entering a goal sector some robot had already
  visited), stage-solve times (the replicas' plan_ms), digest agreement;
- `trajectories.png`: sectors and doors, clutter shaded, furniture, each robot's path
  in its own colour, its position at every stage start numbered, start and end marked
  (needs matplotlib, the `plot` extra; without it the tables are still written and a
  note says why the figure is missing);
- `scene.png` (when read from an MCAP recording): the run's last scene drawn from the
  recording's Foxglove channels alone (shared.tools.sceneplot), what Foxglove shows.

Everything computed depends only on the samples' contents (ticks, not arrival times),
so the live run, its recording and a replay of the recording give the same report.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from shared.wire import keys
from shared.wire.messages import DecodeError, DoorState, End, Pose, Stage, Status, decode

__all__ = ["RunData", "load_recording", "load_run_dir", "load", "compute", "sequences",
           "operators_markdown", "operators_csv", "summary_markdown", "figure",
           "write_reports", "comparable"]

DEFAULT_TICK_HZ = 20.0


@dataclass
class RunData:
    """What the reports need of a run, whatever it was read from."""

    team: str = "default"
    world_name: str = ""
    world: object | None = None  # shared.core.world.World when it could be loaded
    robots: list[int] = field(default_factory=list)
    statuses: list[dict] = field(default_factory=list)  # statuses.jsonl rows, arrival order
    stages: list[dict] = field(default_factory=list)  # epoch, stage, reason, tick, members, visited
    end: dict | None = None
    poses: dict[int, dict[int, tuple[float, float, float, str]]] = field(default_factory=dict)
    doors: dict[str, bool] = field(default_factory=dict)  # true states, latest
    beliefs: dict[str, float] = field(default_factory=dict)  # latest stage's beliefs
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    tick_hz: float = DEFAULT_TICK_HZ
    source: str = ""
    recording: str = ""  # the MCAP file read, if any (its Foxglove channels draw scene.png)
    warnings: list[str] = field(default_factory=list)


# ---- loading ----------------------------------------------------------------------------

def _status_row(st: Status) -> dict:
    return {"robot": st.robot, "epoch": st.epoch, "stage": st.stage, "vertex": st.vertex,
            "action": st.action, "input": st.input_digest, "solution": st.solution_digest,
            "mode": st.mode, "distance": st.distance, "energy": st.energy, "plan_ms": st.plan_ms}


def _stage_row(epoch: int, stage: int, reason: str, tick: int, data: bytes,
               digest: str | None = None) -> dict | None:
    from shared.core.stage import StageInput

    try:
        si = StageInput.decode(data)
    except ValueError:
        return None
    return {"epoch": epoch, "stage": stage, "reason": reason, "tick": tick,
            "digest": digest or si.digest(),
            "members": {m.robot: (m.vertex, m.position.x, m.position.y) for m in si.members},
            "visited": list(si.visited), "goal": list(si.goal),
            "beliefs": {d: ppm / 1e6 for d, ppm in si.beliefs}}


def _end_row(epoch: int, stage: int, status: str, visited, unreachable) -> dict:
    return {"epoch": epoch, "stage": stage, "status": status, "visited": list(visited),
            "unreachable": list(unreachable)}


def load_recording(path: str | Path, world: str | None = None) -> RunData:
    """A run's report data from a recording alone."""
    from shared.wire.recording import iter_records

    warnings: list[str] = []
    header, records = iter_records(path, warnings)
    d = RunData(team=header.team or "default", source=str(path), recording=str(path))
    d.world_name = world or header.world
    meta_robots = header.meta.get("robots") if isinstance(header.meta, dict) else None
    classify = keys.Classifier(d.team)
    seen_stages: set[tuple[int, int]] = set()
    for rec in records:
        kind = classify(rec.key)
        if not kind or rec.kind not in ("put", "reply"):
            continue
        try:
            _take(d, kind, rec.payload, seen_stages)
        except (DecodeError, ValueError, TypeError, IndexError):
            continue
    d.stages.sort(key=lambda r: (r["epoch"], r["stage"]))
    d.warnings.extend(warnings)
    ids = set(d.poses) | {s["robot"] for s in d.statuses}
    for st in d.stages:
        ids |= set(st["members"])
    d.robots = sorted(int(r) for r in meta_robots) if meta_robots else sorted(ids)
    _finish(d)
    return d


def _take(d: RunData, kind: str, payload: bytes, seen_stages: set[tuple[int, int]]) -> None:
    """Add one recorded message of `kind` to d; a stage only the first time it is seen."""
    if kind == "status":
        d.statuses.append(_status_row(decode(payload, Status)))
    elif kind == "pose":
        p = decode(payload, Pose)
        d.poses.setdefault(p.robot, {})[p.tick] = (p.t, p.x, p.y, p.vertex)
    elif kind == "stage":
        m = decode(payload, Stage)
        if (m.epoch, m.stage) not in seen_stages:
            row = _stage_row(m.epoch, m.stage, m.reason, m.tick, m.input)
            if row is not None:
                seen_stages.add((m.epoch, m.stage))
                d.stages.append(row)
    elif kind == "end":
        e = decode(payload, End)
        d.end = _end_row(e.epoch, e.stage, e.status, e.visited, e.unreachable)
    elif kind == "door":
        ds = decode(payload, DoorState)
        d.doors[ds.door] = ds.open
    elif kind in ("state", "world_state"):
        import msgpack

        _take_snapshot(d, kind, msgpack.unpackb(payload, raw=False, strict_map_key=False))


def _take_snapshot(d: RunData, kind: str, snap: object) -> None:
    """The world name from a state snapshot; furniture, doors and tick rate from worldsim's."""
    if not isinstance(snap, dict):
        return
    if not d.world_name and isinstance(snap.get("world"), str):
        d.world_name = snap["world"]
    if kind != "world_state":
        return
    if isinstance(snap.get("boxes"), list):
        d.boxes = [tuple(float(v) for v in b[1:5]) for b in snap["boxes"]
                   if isinstance(b, list) and len(b) >= 5]
    if isinstance(snap.get("doors"), dict):
        for k, v in snap["doors"].items():
            d.doors.setdefault(str(k), bool(v))
    if isinstance(snap.get("tick_hz"), (int, float)) and snap["tick_hz"] > 0:
        d.tick_hz = float(snap["tick_hz"])


def load_run_dir(run_dir: str | Path, world=None) -> RunData:
    """A `nashteam run` folder's report data: stage log and statuses.jsonl for stages and
    operators, run.mcap (if recorded) for trajectories, doors and furniture."""
    from shared.wire.stagelog import replay

    run_dir = Path(run_dir)
    wname = world.name if hasattr(world, "name") else world
    rec = run_dir / "run.mcap"
    if rec.exists():
        d = load_recording(rec, world=wname)
    else:
        d = RunData(world_name=wname or "")
        d.warnings.append(f"{rec} missing: no trajectories")
    if hasattr(world, "sectors"):
        d.world = world
    d.source = str(run_dir)
    statuses = run_dir / "statuses.jsonl"
    if statuses.exists():
        d.statuses = [json.loads(x) for x in statuses.read_text(encoding="utf-8").splitlines()
                      if x.strip()]
    log = replay(run_dir / "stages.log")
    d.warnings.extend(log.warnings)
    stages, end = [], None
    for r in log.records:
        if r.get("type") == "stage":
            row = _stage_row(r["epoch"], r["stage"], r.get("reason", ""), r.get("tick", 0),
                             r["input"], r.get("digest"))
            if row is not None:
                stages.append(row)
        elif r.get("type") == "end":
            end = _end_row(r["epoch"], r["stage"], r["status"], r["visited"], r["unreachable"])
    if stages or end:
        d.stages, d.end = stages, end
    summary = run_dir / "summary.json"
    if not d.world_name and summary.exists():
        try:
            d.world_name = json.loads(summary.read_text(encoding="utf-8")).get("world", "")
        except ValueError:
            pass
    if not d.robots:
        d.robots = sorted({s["robot"] for s in d.statuses})
    _finish(d)
    return d


def load(path: str | Path, world: str | None = None) -> RunData:
    """A recording file or a run folder."""
    p = Path(path)
    return load_run_dir(p, world) if p.is_dir() else load_recording(p, world)


def _finish(d: RunData) -> None:
    if d.world is None and d.world_name:
        from shared.core.worldfile import WorldError, load_world

        try:
            d.world = load_world(d.world_name)
        except (WorldError, OSError, ValueError) as e:
            d.warnings.append(f"world {d.world_name!r} could not be loaded ({e}): no map")
    if d.stages:
        d.beliefs = dict(d.stages[-1]["beliefs"])


# ---- computing --------------------------------------------------------------------------

def sequences(statuses: list[dict], robots: list[int]) -> dict[int, list[str]]:
    """Each robot's operators from its statuses, in stage order, an action carried on over
    several stages counted once."""
    per: dict[int, dict[tuple[int, int], str]] = {r: {} for r in robots}
    for d in statuses:
        if d["robot"] in per and d["input"] and d.get("mode", "run") == "run":
            per[d["robot"]][(d["epoch"], d["stage"])] = d["action"]
    out = {}
    for r, by_stage in per.items():
        seq: list[str] = []
        for sid in sorted(by_stage):
            if not seq or seq[-1] != by_stage[sid]:
                seq.append(by_stage[sid])
        out[r] = seq
    return out


def _track(d: RunData, r: int, t0: int, t1: int) -> list[tuple[int, float, float, str]]:
    return [(k, v[1], v[2], v[3]) for k, v in sorted(d.poses.get(r, {}).items()) if t0 <= k <= t1]


def _time_at(d: RunData, tick: int) -> float:
    for per in d.poses.values():
        if tick in per:
            return per[tick][0]
    return tick / d.tick_hz


def compute(d: RunData) -> dict:
    """Everything the reports show, as plain data (the content of report.json)."""
    robots = d.robots
    seqs = sequences(d.statuses, robots)
    first_tick = d.stages[0]["tick"] if d.stages else min(
        (min(p) for p in d.poses.values() if p), default=0)
    goal = list(d.stages[0]["goal"]) if d.stages else (list(d.world.goal) if d.world else [])
    goal_set = set(goal)
    all_ticks = sorted({k for per in d.poses.values() for k in per if k >= first_tick})
    events = _vertex_changes(d, first_tick, all_ticks[-1] if all_ticks else -1)
    visited = set(d.stages[0]["visited"]) if d.stages else set()
    entries, redundant, covered_at = _goal_entries(events, robots, goal_set, visited)
    end_tick = covered_at if covered_at is not None else (
        all_ticks[-1] if all_ticks else d.stages[-1]["tick"] if d.stages else first_tick)
    sim_time = round(_time_at(d, end_tick) - _time_at(d, first_tick), 3) if (
        d.stages or all_ticks) else 0.0
    last_status, plan, disagreements = _replicas(d.statuses, robots)
    per_robot = {str(r): _robot_summary(d, r, len(seqs[r]), (first_tick, end_tick),
                                        (entries[r], redundant[r]), last_status.get(r, {}), plan[r])
                 for r in robots}
    return {
        "world": d.world_name, "team": d.team, "robots": robots,
        "status": (d.end or {}).get("status", "unknown"),
        "unreachable": (d.end or {}).get("unreachable", []),
        "operators": {str(r): seqs[r] for r in robots},
        "stages": len(d.stages), "stage_table": _stage_table(d, first_tick),
        "sim_time": sim_time, "visited": len(visited & goal_set) if goal_set else len(visited),
        "goal": len(goal_set),
        "robots_summary": per_robot,
        "redundant_entries": sum(redundant.values()),
        "digest_disagreements": disagreements,
        "doors": {k: ("open" if v else "closed") for k, v in sorted(d.doors.items())},
        "beliefs": d.beliefs,
        "warnings": list(d.warnings),
    }


def _vertex_changes(d: RunData, first_tick: int, last_tick: int) -> list[tuple[int, int, str]]:
    """(tick, robot, vertex) each time a robot's pose changes vertex, in tick order."""
    events = []
    last_vertex: dict[int, str] = {}
    for r in d.robots:
        for k, _x, _y, v in _track(d, r, first_tick, last_tick):
            if last_vertex.get(r) != v:
                if r in last_vertex:
                    events.append((k, r, v))
                last_vertex[r] = v
    return sorted(events)


def _goal_entries(events: list[tuple[int, int, str]], robots: list[int], goal: set[str],
                  visited: set[str]) -> tuple[dict[int, int], dict[int, int], int | None]:
    """Each robot's goal-sector entries, those into a sector already visited, and the tick the
    goal was covered (None if never); `visited` gains every sector entered."""
    entries = {r: 0 for r in robots}
    redundant = {r: 0 for r in robots}
    covered_at = None
    for k, r, v in events:
        if v not in goal:
            continue
        entries[r] += 1
        if v in visited:
            redundant[r] += 1
        else:
            visited.add(v)
            if covered_at is None and goal <= visited:
                covered_at = k
    return entries, redundant, covered_at


def _replicas(statuses: list[dict], robots: list[int]
              ) -> tuple[dict[int, dict], dict[int, list[float]], list[str]]:
    """Each robot's last status and its plan_ms per stage solved, and the stages ("epoch:stage")
    whose replicas disagreed on the input or the solution digest."""
    last_status: dict[int, dict] = {}
    plan: dict[int, list[float]] = {r: [] for r in robots}
    by_stage: dict[tuple[int, int], dict[int, tuple[str, str]]] = {}
    for s in statuses:
        last_status[s["robot"]] = s
        if s["input"] and s.get("mode", "run") == "run" and s["robot"] in plan:
            key = (s["epoch"], s["stage"])
            if s["robot"] not in by_stage.setdefault(key, {}):
                plan[s["robot"]].append(float(s.get("plan_ms", 0.0)))
            by_stage[key][s["robot"]] = (s["input"], s["solution"])
    disagreements = [f"{e}:{n}" for (e, n), per in sorted(by_stage.items())
                     if len({i for i, _ in per.values()}) > 1 or len({x for _, x in per.values()}) > 1]
    return last_status, plan, disagreements


def _robot_summary(d: RunData, r: int, operators: int, span: tuple[int, int],
                   entries: tuple[int, int], last: dict, plan_ms: list[float]) -> dict:
    """Robot r's row of the summary: odometry from its last status, its path over the ticks
    of `span`, its (entries, redundant entries) and its stage-solve times."""
    tr = _track(d, r, *span)
    length = sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in zip(tr, tr[1:]))
    return {
        "operators": operators,
        "distance": round(float(last.get("distance", 0.0)), 3),
        "energy": round(float(last.get("energy", 0.0)), 3),
        "path_length": round(length, 3),
        "sector_entries": entries[0], "redundant_entries": entries[1],
        "plan_ms_mean": round(sum(plan_ms) / len(plan_ms), 3) if plan_ms else 0.0,
        "plan_ms_max": round(max(plan_ms), 3) if plan_ms else 0.0,
        "start": list(tr[0][1:3]) if tr else None, "end": list(tr[-1][1:3]) if tr else None,
    }


def _stage_table(d: RunData, first_tick: int) -> list[dict]:
    """The stage table: a row per stage, its time counted from the first stage's tick."""
    t0 = _time_at(d, first_tick)
    return [{"n": i + 1, "epoch": st["epoch"], "stage": st["stage"], "reason": st["reason"],
             "tick": st["tick"], "t": round(_time_at(d, st["tick"]) - t0, 3),
             "visited": len(st["visited"]), "members": sorted(st["members"]),
             "digest": st["digest"][:12]} for i, st in enumerate(d.stages)]


def comparable(rep: dict) -> dict:
    """The parts of a report that must be equal for the same run, however it was read."""
    return {k: rep[k] for k in ("world", "robots", "status", "operators", "stages", "sim_time",
                                "visited", "goal", "robots_summary", "redundant_entries",
                                "digest_disagreements")}


# ---- text ---------------------------------------------------------------------------------

def _table_rows(rep: dict) -> tuple[list[str], list[list[str]]]:
    robots = rep["robots"]
    seqs = rep["operators"]
    head = ["n"] + [f"Robot {r}" for r in robots]
    depth = max((len(seqs[str(r)]) for r in robots), default=0)
    rows = [[str(k + 1)] + [seqs[str(r)][k] if k < len(seqs[str(r)]) else "" for r in robots]
            for k in range(depth)]
    return head, rows


def operators_markdown(rep: dict) -> str:
    head, rows = _table_rows(rep)
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def operators_csv(rep: dict) -> str:
    head, rows = _table_rows(rep)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    w.writerows(rows)
    return buf.getvalue()


def summary_markdown(rep: dict) -> str:
    L = [f"# Run report: {rep['world'] or 'unknown world'} (team {rep['team']})", ""]
    st = rep["status"] + (f" (unreachable: {', '.join(rep['unreachable'])})"
                          if rep["unreachable"] else "")
    L += [f"- status: {st}", f"- stages: {rep['stages']}",
          f"- simulated time: {rep['sim_time']:.2f} s (stage 1 to the goal covered)",
          f"- visited: {rep['visited']}/{rep['goal']} goal sectors",
          f"- redundant sector entries: {rep['redundant_entries']}",
          f"- digest disagreements: {len(rep['digest_disagreements'])}", ""]
    L += ["## Operators (paper notation)", "", operators_markdown(rep)]
    L += ["## Robots", "",
          "| robot | operators | distance [m] | energy | path length [m] | sector entries "
          "| redundant | plan ms mean | plan ms max |", "|" + "---|" * 9]
    for r, v in rep["robots_summary"].items():
        L.append(f"| {r} | {v['operators']} | {v['distance']:.2f} | {v['energy']:.2f} | "
                 f"{v['path_length']:.2f} | {v['sector_entries']} | {v['redundant_entries']} | "
                 f"{v['plan_ms_mean']:.2f} | {v['plan_ms_max']:.2f} |")
    L += ["", "## Stages", "", "| n | id | reason | tick | t [s] | visited | members |",
          "|---|---|---|---|---|---|---|"]
    for s in rep["stage_table"]:
        L.append(f"| {s['n']} | {s['epoch']}:{s['stage']} | {s['reason']} | {s['tick']} | "
                 f"{s['t']:.2f} | {s['visited']} | {' '.join(map(str, s['members']))} |")
    if rep["doors"]:
        L += ["", "## Doors", "", "| door | state | belief |", "|---|---|---|"]
        for k, v in rep["doors"].items():
            b = rep["beliefs"].get(k)
            L.append(f"| {k} | {v} | {'' if b is None else f'{b:.2f}'} |")
    if rep["warnings"]:
        L += ["", "## Notes", ""] + [f"- {w}" for w in rep["warnings"]]
    return "\n".join(L) + "\n"


# ---- figure -------------------------------------------------------------------------------

COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def draw_office(ax, world, doors: dict[str, bool] | None = None, boxes=(), beliefs=None) -> None:
    """Sectors (clutter shaded, labelled), furniture and doors on a matplotlib axes."""
    from matplotlib.patches import Circle, Rectangle

    doors = doors or {}
    beliefs = beliefs or {}
    for s in world.sectors:
        shade = min(1.0, 0.08 + 0.55 * s.clutter) if s.clutter > 0 else 0.0
        ax.add_patch(Rectangle((s.xmin, s.ymin), s.xmax - s.xmin, s.ymax - s.ymin,
                               facecolor=(0.35, 0.35, 0.35, shade), edgecolor="black", lw=1.6,
                               zorder=1))
        label = s.name + (f"\nc={s.clutter:g}" if s.clutter > 0 else "")
        ax.text(s.xmin + 0.12, s.ymax - 0.12, label, ha="left", va="top", fontsize=8,
                color="black", zorder=6)
    for b in boxes:
        x0, y0, x1, y1 = b
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="#8c6d46",
                               edgecolor="#5a4328", lw=0.6, alpha=0.8, zorder=2))
    for dr in world.doors:
        is_open = doors.get(dr.id, True)
        belief = beliefs.get(dr.id, dr.open_probability)
        ax.add_patch(Circle((dr.cx, dr.cy), dr.radius, facecolor="white" if is_open else "#f4c7c3",
                            edgecolor="tab:green" if is_open else "tab:red",
                            lw=1.2, ls="-" if belief >= 0.999 else "--", zorder=3))
        ax.text(dr.cx, dr.cy, dr.name.replace("D", "D", 1), ha="center", va="center",
                fontsize=6, color="#333333", zorder=6)
    ax.set_xlim(-0.2, world.width + 0.2)
    ax.set_ylim(-0.2, world.height + 0.2)
    ax.set_aspect("equal")


def figure(d: RunData, rep: dict, path: str | Path) -> None:
    """The Fig. 5-style trajectory figure as a PNG (matplotlib with the Agg backend)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    w = d.world
    fig, ax = plt.subplots(figsize=(13, 9.2) if w is None else
                           (12.5, 11.0 * w.height / w.width + 1.0), dpi=110)
    if w is not None:
        draw_office(ax, w, d.doors, d.boxes, d.beliefs)
    first = d.stages[0]["tick"] if d.stages else 0
    for i, r in enumerate(d.robots):
        c = COLOURS[i % len(COLOURS)]
        tr = _track(d, r, first, 1 << 62)
        if tr:
            xs, ys = [p[1] for p in tr], [p[2] for p in tr]
            ax.plot(xs, ys, "-", color=c, lw=2.0, alpha=0.9, zorder=4, label=f"robot {r}")
            ax.plot(xs[0], ys[0], "s", color=c, ms=10, mec="black", zorder=7)
            ax.plot(xs[-1], ys[-1], "*", color=c, ms=16, mec="black", zorder=7)
        for st in d.stages:
            m = st["members"].get(r)
            if m is None:
                continue
            ax.plot(m[1], m[2], "o", color=c, ms=5, mec="black", mew=0.5, zorder=8)
            n = d.stages.index(st) + 1
            ax.annotate(str(n), (m[1], m[2]), xytext=(3, 3), textcoords="offset points",
                        fontsize=6.5, color=c, zorder=9)
    ax.plot([], [], "s", color="grey", mec="black", label="start")
    ax.plot([], [], "*", color="grey", mec="black", ms=12, label="end")
    ax.plot([], [], "o", color="grey", mec="black", ms=5, label="stage start (n)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    ops = "; ".join(f"R{r}: {' '.join(rep['operators'][str(r)])}" for r in d.robots)
    ax.set_title(f"{d.world_name or 'run'}: {rep['stages']} stages, "
                 f"{rep['sim_time']:.1f} s simulated, status {rep['status']}", fontsize=11)
    fig.text(0.02, 0.01, _wrap(ops, 150), fontsize=7, va="bottom", family="monospace")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path)
    plt.close(fig)


def _wrap(s: str, width: int) -> str:
    out, line = [], ""
    for part in s.split("; "):
        if line and len(line) + len(part) + 2 > width:
            out.append(line)
            line = part
        else:
            line = f"{line}; {part}" if line else part
    out.append(line)
    return "\n".join(out)


def _scene_png(d: RunData, out: Path, notes: list[str]) -> list[Path]:
    """scene.png: the recording's last scene drawn from its Foxglove channels."""
    if not d.recording:
        return []
    from shared.wire.recording import RecordingError

    try:
        import matplotlib  # noqa: F401

        from shared.tools.sceneplot import draw

        draw(d.recording, out / "scene.png")
    except ImportError as e:
        notes.append(f"{e.name} is not installed (pip install 'nashteam[mcap,plot]'): "
                     "no scene.png")
        return []
    except (RecordingError, ValueError, AttributeError, IndexError) as e:
        notes.append(f"scene.png could not be drawn from {d.recording}: {e}")
        return []
    return [out / "scene.png"]


def write_reports(d: RunData, out_dir: str | Path) -> tuple[list[Path], list[str]]:
    """Write every report into out_dir; return the files written and notes (e.g. no figure)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = compute(d)
    notes: list[str] = []
    files = {"operators.md": operators_markdown(rep), "operators.csv": operators_csv(rep),
             "report.json": json.dumps(rep, indent=1, sort_keys=True) + "\n"}
    written = []
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
        written.append(out / name)
    png = out / "trajectories.png"
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        notes.append("matplotlib is not installed (pip install 'nashteam[plot]'): "
                     "no trajectories.png")
    else:
        if d.world is None:
            notes.append("world unknown: trajectories drawn without the map")
        figure(d, rep, png)
        written.append(png)
    written += _scene_png(d, out, notes)
    rep_notes = rep["warnings"] + notes
    md = summary_markdown({**rep, "warnings": rep_notes})
    (out / "summary.md").write_text(md, encoding="utf-8")
    written.insert(3, out / "summary.md")
    return written, notes
