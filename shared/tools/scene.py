"""The team as Foxglove channels: one computation for recordings and the live view.

`Scene.take(record)` turns each raw sample (shared.wire.recording.Record) into messages of
channels that Foxglove (and any MCAP tool that knows the foxglove schemas) renders
without plugins. The MCAP writer (`nashteam run`, `nashteam record`) writes them next to
the raw samples; `nashteam view --foxglove` logs the very same bytes to a Foxglove
WebSocket server. Schemas are the foxglove-sdk's own (protobuf FileDescriptorSets named
`foxglove.*`); the plot channels are JSON with a small JSON schema.

| topic | schema | from | content |
|---|---|---|---|
| `/office` | foxglove.SceneUpdate | world, world state, stages, statuses, doors | sectors shaded by clutter (grey) and visited (green), walls, doors coloured by state (green open, red closed) with their belief as opacity and label, furniture |
| `/robots` | foxglove.SceneUpdate | poses, statuses | each robot's body, heading and its current operator |
| `/robot/<id>/pose` | foxglove.PoseInFrame | poses | the robot's pose in the `office` frame |
| `/robot/<id>/trail` | foxglove.PosesInFrame | poses | the path so far (a point every 5 cm) |
| `/robot/<id>/scan` | foxglove.LaserScan | scans | the 8 range rays, counter-clockwise from the heading, measured from the robot's centre (worldsim's rim ranges plus the radius) |
| `/tf` | foxglove.FrameTransform | poses | office -> robot_<id> |
| `/log` | foxglove.Log | stages, statuses, doors, end, liveliness | stage events and each robot's new operator |
| `/robot/<id>/stats` | nashteam.RobotStats (JSON) | statuses | distance, energy, stage, plan ms: plottable |
| `/robot/<id>/operators` | nashteam.Operators (JSON) | statuses | the robot's operator sequence (paper notation) so far |
| `/team` | nashteam.Team (JSON) | stages, statuses, end | stage, reason, the visited set and its size |

Needs the foxglove-sdk (the `mcap` extra); only a process that records or serves imports it.
"""

from __future__ import annotations

import json
import math
from typing import Callable

from shared.wire import keys
from shared.wire.messages import DoorState, End, Pose, Scan, Stage, Status, decode
from shared.wire.recording import Derived, Record, Schema

__all__ = ["FRAME", "Scene", "schema_of", "JSON_SCHEMAS", "RAY_ANGLES"]

FRAME = "office"
RAY_ANGLES = tuple(i * 2 * math.pi / 8 for i in range(8))  # counter-clockwise from the heading
_TRAIL_STEP = 0.05  # m between trail points
_TRAIL_EVERY = 0.5  # simulated s between trail messages of one robot
# tab10, as the reports draw the robots
_RGB = ((0.12, 0.47, 0.71), (0.84, 0.15, 0.16), (0.17, 0.63, 0.17), (0.58, 0.40, 0.74),
        (1.00, 0.50, 0.05), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.74, 0.74, 0.13),
        (0.09, 0.75, 0.81), (0.50, 0.50, 0.50))


def _json_schema(title: str, props: dict) -> Schema:
    doc = {"title": title, "type": "object", "properties": props,
           "required": sorted(props)}
    return Schema(title, "jsonschema", json.dumps(doc, sort_keys=True).encode())


_INT, _NUM, _STR = {"type": "integer"}, {"type": "number"}, {"type": "string"}
_STRS, _INTS = ({"type": "array", "items": _STR}, {"type": "array", "items": _INT})
JSON_SCHEMAS = {
    "stats": _json_schema("nashteam.RobotStats", {
        "robot": _INT, "t": _NUM, "epoch": _INT, "stage": _INT, "vertex": _STR,
        "action": _STR, "distance": _NUM, "energy": _NUM, "plan_ms": _NUM, "visited": _INT}),
    "operators": _json_schema("nashteam.Operators", {
        "robot": _INT, "epoch": _INT, "stage": _INT, "operators": _STRS, "latest": _STR}),
    "team": _json_schema("nashteam.Team", {
        "epoch": _INT, "stage": _INT, "reason": _STR, "tick": _INT, "members": _INTS,
        "visited": _STRS, "visited_count": _INT, "goal_count": _INT, "status": _STR}),
}
_SCHEMAS: dict[str, Schema] = {}


def schema_of(cls) -> Schema:
    """The MCAP schema of a foxglove-sdk message class (cached)."""
    s = _SCHEMAS.get(cls.__name__)
    if s is None:
        fs = cls.get_schema()
        s = _SCHEMAS[cls.__name__] = Schema(fs.name, fs.encoding, bytes(fs.data))
    return s


def _fox():
    import foxglove.messages as fm

    return fm


def _ts(t_ns: int):
    from foxglove.messages import Timestamp

    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _yaw(fm, theta: float):
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _pose(fm, x: float, y: float, theta: float = 0.0, z: float = 0.0):
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=_yaw(fm, theta))


def _colour(fm, rgb, a: float = 1.0):
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


class _Robot:
    """What the scene keeps of one robot."""

    def __init__(self, rid: int):
        self.id, self.rgb = rid, _RGB[(rid - 1) % len(_RGB)]  # robot i in the reports' colour
        self.trail: list[tuple[float, float, float]] = []
        self.trail_sent_t = -math.inf
        self.trail_sent_n = 0
        self.action = ""
        self.by_stage: dict[tuple[int, int], str] = {}
        self.operators: list[str] = []


class Scene:
    """The derived channels of one team, fed raw records in order.

    `world` is a loaded shared.core.world.World, or None: then the world named by the
    first state reply (or `world_name`) is loaded with `load` when it is first needed.
    """

    def __init__(self, team: str, world=None, world_name: str = "",
                 load: Callable[[str], object] | None = None):
        self.team = team
        self.world = world
        self.world_name = world_name or (world.name if world is not None else "")
        self._load = load if load is not None else _load_world
        self._load_tried: set[str] = set()
        self._kind = keys.Classifier(team)
        self.robots: dict[int, _Robot] = {}
        self.visited: set[str] = set()
        self.doors: dict[str, bool] = {}
        self.beliefs: dict[str, float] = {}
        self.boxes: list[tuple[float, float, float, float]] = []
        self.stage: tuple[int, int, str, int, tuple[int, ...]] = (0, 0, "", 0, ())
        self.status = "running"
        self._office_dirty = True

    # ---- input ------------------------------------------------------------------------

    def take(self, rec: Record) -> list[Derived]:
        """The derived messages one raw record makes (possibly none); raises (DecodeError,
        ValueError) for a sample it cannot read, which the writer counts as not kept."""
        kind = self._kind(rec.key)
        out: list[Derived] = []
        if kind == "alive":
            out += self._liveliness(rec)
        elif rec.kind == "put" and kind in _HANDLERS:
            out += _HANDLERS[kind](self, rec)  # DecodeError for a bad sample: the caller counts
        elif rec.kind == "reply" and kind in ("state", "world_state"):
            self._snapshot(kind, rec.payload)
        self._ensure_world()
        if self.world is not None and self._office_dirty:
            out.append(self.office(rec.t_ns))
        return out

    def _ensure_world(self) -> None:
        name = self.world_name
        if self.world is None and name and name not in self._load_tried:
            self._load_tried.add(name)
            self.world = self._load(name)
            self._office_dirty = self.world is not None

    def _snapshot(self, kind: str, payload: bytes) -> None:
        import msgpack

        snap = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        if not isinstance(snap, dict):
            return
        if not self.world_name and isinstance(snap.get("world"), str):
            self.world_name = snap["world"]
        if kind != "world_state":
            return
        boxes = [tuple(float(v) for v in b[1:5]) for b in snap.get("boxes") or []
                 if isinstance(b, list) and len(b) >= 5]
        if boxes and boxes != self.boxes:
            self.boxes = boxes
            self._office_dirty = True
        for k, v in (snap.get("doors") or {}).items():
            if str(k) not in self.doors:
                self.doors[str(k)] = bool(v)
                self._office_dirty = True

    def _robot(self, rid: int) -> _Robot:
        r = self.robots.get(rid)
        if r is None:
            r = self.robots[rid] = _Robot(rid)
        return r

    def _json(self, topic: str, which: str, t_ns: int, obj: dict) -> Derived:
        return Derived(topic, JSON_SCHEMAS[which], "json", t_ns,
                       json.dumps(obj, sort_keys=True).encode())

    def _proto(self, topic: str, msg, t_ns: int) -> Derived:
        return Derived(topic, schema_of(type(msg)), "protobuf", t_ns, msg.encode())

    def _log(self, t_ns: int, text: str, name: str, warn: bool = False) -> Derived:
        fm = _fox()
        level = fm.LogLevel.Warning if warn else fm.LogLevel.Info
        return self._proto("/log", fm.Log(timestamp=_ts(t_ns), level=level, message=text,
                                          name=name), t_ns)

    # ---- per message ------------------------------------------------------------------

    def _on_pose(self, rec: Record) -> list[Derived]:
        fm = _fox()
        p = decode(rec.payload, Pose)
        r = self._robot(p.robot)
        ts = _ts(rec.t_ns)
        pose = _pose(fm, p.x, p.y, p.theta)
        out = [self._proto(f"/robot/{p.robot}/pose",
                           fm.PoseInFrame(timestamp=ts, frame_id=FRAME, pose=pose), rec.t_ns),
               self._proto("/tf", fm.FrameTransform(
                   timestamp=ts, parent_frame_id=FRAME, child_frame_id=f"robot_{p.robot}",
                   translation=fm.Vector3(x=p.x, y=p.y, z=0.0), rotation=_yaw(fm, p.theta)),
                   rec.t_ns),
               self._proto("/robots", fm.SceneUpdate(entities=[self._body(fm, r, p, ts)]),
                           rec.t_ns)]
        if not r.trail or math.hypot(r.trail[-1][0] - p.x, r.trail[-1][1] - p.y) >= _TRAIL_STEP:
            r.trail.append((p.x, p.y, p.theta))
        if len(r.trail) > r.trail_sent_n and p.t - r.trail_sent_t >= _TRAIL_EVERY:
            r.trail_sent_t = p.t
            out.append(self._trail(fm, r, rec.t_ns))
        return out

    def _trail(self, fm, r: _Robot, t_ns: int) -> Derived:
        r.trail_sent_n = len(r.trail)
        poses = [_pose(fm, x, y, th) for x, y, th in r.trail]
        return self._proto(f"/robot/{r.id}/trail", fm.PosesInFrame(
            timestamp=_ts(t_ns), frame_id=FRAME, poses=poses), t_ns)

    def _body(self, fm, r: _Robot, p: Pose, ts):
        rad = self.world.params.robot_diameter / 2 if self.world is not None else 0.2
        return fm.SceneEntity(
            timestamp=ts, frame_id=FRAME, id=f"robot/{r.id}",
            cylinders=[fm.CylinderPrimitive(pose=_pose(fm, p.x, p.y, p.theta, 0.1),
                                            size=fm.Vector3(x=2 * rad, y=2 * rad, z=0.2),
                                            bottom_scale=1.0, top_scale=1.0,
                                            color=_colour(fm, r.rgb))],
            arrows=[fm.ArrowPrimitive(pose=_pose(fm, p.x, p.y, p.theta, 0.22),
                                      shaft_length=rad, shaft_diameter=0.05,
                                      head_length=0.12, head_diameter=0.12,
                                      color=_colour(fm, (1, 1, 1)))],
            texts=[fm.TextPrimitive(pose=_pose(fm, p.x, p.y + rad + 0.15, 0.0, 0.4),
                                    billboard=True, font_size=14, scale_invariant=True,
                                    color=_colour(fm, r.rgb),
                                    text=f"R{r.id} {r.action}".strip())])

    def _on_scan(self, rec: Record) -> list[Derived]:
        fm = _fox()
        s = decode(rec.payload, Scan)
        self._robot(s.robot)
        rad = self.world.params.robot_diameter / 2 if self.world is not None else 0.0
        return [self._proto(f"/robot/{s.robot}/scan", fm.LaserScan(
            timestamp=_ts(rec.t_ns), frame_id=FRAME, pose=_pose(fm, s.x, s.y, s.theta, 0.1),
            start_angle=RAY_ANGLES[0], end_angle=RAY_ANGLES[-1],
            ranges=[r + rad for r in s.ranges]), rec.t_ns)]  # from the centre, not the rim

    def _on_status(self, rec: Record) -> list[Derived]:
        st = decode(rec.payload, Status)
        r = self._robot(st.robot)
        r.action = st.action
        out = [self._json(f"/robot/{st.robot}/stats", "stats", rec.t_ns, {
            "robot": st.robot, "t": rec.t_ns / 1e9, "epoch": st.epoch, "stage": st.stage,
            "vertex": st.vertex, "action": st.action, "distance": st.distance,
            "energy": st.energy, "plan_ms": st.plan_ms, "visited": len(st.visited)})]
        if st.input_digest and st.mode == "run":
            r.by_stage[(st.epoch, st.stage)] = st.action
            seq = _carried_once(r.by_stage)
            if seq != r.operators:
                if seq[:len(r.operators)] == r.operators:
                    out += [self._log(rec.t_ns, f"robot {st.robot}: {op} (stage "
                                      f"{st.epoch}:{st.stage})", f"agent/{st.robot}")
                            for op in seq[len(r.operators):]]
                r.operators = seq
                out.append(self._json(f"/robot/{st.robot}/operators", "operators", rec.t_ns, {
                    "robot": st.robot, "epoch": st.epoch, "stage": st.stage,
                    "operators": list(seq), "latest": seq[-1] if seq else ""}))
        out += self._visit(rec.t_ns, st.visited)
        return out

    def _visit(self, t_ns: int, visited) -> list[Derived]:
        new = set(visited) - self.visited
        if not new:
            return []
        self.visited |= new
        self._office_dirty = True
        if self.stage[:2] == (0, 0):
            # an agent's status of stage 1 reached the recorder before the stage itself (they
            # come by different links): the stage's own /team message carries the set
            return []
        return [self._team(t_ns)]

    def _team(self, t_ns: int) -> Derived:
        e, n, reason, tick, members = self.stage
        goal = len(self.world.goal) if self.world is not None else 0
        goal_set = set(self.world.goal) if self.world is not None else self.visited
        return self._json("/team", "team", t_ns, {
            "epoch": e, "stage": n, "reason": reason, "tick": tick, "members": list(members),
            "visited": sorted(self.visited), "visited_count": len(self.visited & goal_set),
            "goal_count": goal, "status": self.status})

    def _on_stage(self, rec: Record) -> list[Derived]:
        from shared.core.stage import StageInput

        m = decode(rec.payload, Stage)
        if (m.epoch, m.stage) <= self.stage[:2]:
            return []  # a repeat
        si = StageInput.decode(m.input)
        self.stage = (m.epoch, m.stage, m.reason, m.tick,
                      tuple(sorted(x.robot for x in si.members)))
        beliefs = {d: ppm / 1e6 for d, ppm in si.beliefs}
        if beliefs != self.beliefs:
            self.beliefs = beliefs
            self._office_dirty = True
        self.visited |= set(si.visited)
        self._office_dirty = True
        goal = f"/{len(si.goal)}" if si.goal else ""
        return [self._log(rec.t_ns, f"stage {m.epoch}:{m.stage} ({m.reason}) members "
                          f"{','.join(map(str, self.stage[4]))} visited "
                          f"{len(set(si.visited) & set(si.goal))}{goal}", "coordinator"),
                self._team(rec.t_ns)]

    def _on_end(self, rec: Record) -> list[Derived]:
        e = decode(rec.payload, End)
        self.status = e.status
        self.visited |= set(e.visited)
        self._office_dirty = True
        text = f"end {e.status} at stage {e.epoch}:{e.stage}, visited {len(e.visited)}"
        if e.unreachable:
            text += f", unreachable {', '.join(e.unreachable)}"
        out = [self._log(rec.t_ns, text, "coordinator", warn=e.status != "complete"),
               self._team(rec.t_ns)]
        fm = _fox()
        out += [self._trail(fm, r, rec.t_ns) for r in self.robots.values() if r.trail]
        return out

    def _on_door(self, rec: Record) -> list[Derived]:
        d = decode(rec.payload, DoorState)
        if self.doors.get(d.door) == d.open:
            return []
        known = d.door in self.doors
        self.doors[d.door] = d.open
        self._office_dirty = True
        if not known and d.open:
            return []  # the first report of an open door is not news
        return [self._log(rec.t_ns, f"door {d.door} {'opened' if d.open else 'closed'}",
                          "worldsim", warn=not d.open)]

    def _liveliness(self, rec: Record) -> list[Derived]:
        who = keys.parse_alive(rec.key)
        if who is None or rec.kind not in ("alive", "gone"):
            return []
        name = who[0] + (f"/{who[1]}" if who[1] else "")
        return [self._log(rec.t_ns, f"{name} {'joined' if rec.kind == 'alive' else 'left'}",
                          name, warn=rec.kind == "gone" and self.status == "running")]

    # ---- the office ---------------------------------------------------------------------

    def office(self, t_ns: int) -> Derived:
        """The office as it is now: one SceneUpdate replacing every office entity."""
        fm = _fox()
        w = self.world
        ts = _ts(t_ns)
        ents = [self._sector(fm, s, ts) for s in w.sectors]
        ents.append(self._walls(fm, ts))
        ents += [self._door(fm, d, ts) for d in w.doors]
        ents.append(fm.SceneEntity(timestamp=ts, frame_id=FRAME, id="furniture", cubes=[
            fm.CubePrimitive(pose=_pose(fm, (x0 + x1) / 2, (y0 + y1) / 2, 0.0, 0.15),
                             size=fm.Vector3(x=x1 - x0, y=y1 - y0, z=0.3),
                             color=fm.Color(r=0.55, g=0.43, b=0.27, a=0.9))
            for x0, y0, x1, y1 in self.boxes]))
        self._office_dirty = False
        return self._proto("/office", fm.SceneUpdate(entities=ents), t_ns)

    def _sector(self, fm, s, ts):
        seen = s.id in self.visited
        grey = 0.96 - 0.45 * min(1.0, s.clutter)  # clutter: darker
        rgb = (grey * 0.78, grey, grey * 0.78) if seen else (grey,) * 3  # visited: green
        label = s.name + (f" c={s.clutter:g}" if s.clutter > 0 else "") + (" ✓" if seen else "")
        return fm.SceneEntity(
            timestamp=ts, frame_id=FRAME, id=f"sector/{s.id}",
            metadata=[fm.KeyValuePair(key="visited", value=str(seen).lower()),
                      fm.KeyValuePair(key="clutter", value=f"{s.clutter:g}")],
            cubes=[fm.CubePrimitive(pose=_pose(fm, (s.xmin + s.xmax) / 2, (s.ymin + s.ymax) / 2,
                                               0.0, -0.01),
                                    size=fm.Vector3(x=s.xmax - s.xmin, y=s.ymax - s.ymin, z=0.02),
                                    color=_colour(fm, rgb))],
            texts=[fm.TextPrimitive(pose=_pose(fm, s.xmin + 0.5, s.ymax - 0.3, 0.0, 0.05),
                                    billboard=True, font_size=12, scale_invariant=True,
                                    color=_colour(fm, (0, 0, 0)), text=label)])

    def _walls(self, fm, ts):
        from shared.core.world import wall_segments

        pts = []
        for (x0, y0), (x1, y1) in wall_segments(self.world):
            pts += [fm.Point3(x=x0, y=y0, z=0.0), fm.Point3(x=x1, y=y1, z=0.0)]
        return fm.SceneEntity(timestamp=ts, frame_id=FRAME, id="walls", lines=[
            fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, thickness=0.08,
                             points=pts, color=_colour(fm, (0.1, 0.1, 0.1)))])

    def _door(self, fm, d, ts):
        is_open = self.doors.get(d.id, True)
        belief = self.beliefs.get(d.id, d.open_probability)
        rgb = (0.17, 0.63, 0.17) if is_open else (0.84, 0.15, 0.16)
        return fm.SceneEntity(
            timestamp=ts, frame_id=FRAME, id=f"door/{d.id}",
            metadata=[fm.KeyValuePair(key="open", value=str(is_open).lower()),
                      fm.KeyValuePair(key="belief", value=f"{belief:.3f}")],
            cylinders=[fm.CylinderPrimitive(pose=_pose(fm, d.cx, d.cy, 0.0, 0.01),
                                            size=fm.Vector3(x=2 * d.radius, y=2 * d.radius,
                                                            z=0.02),
                                            bottom_scale=1.0, top_scale=1.0,
                                            color=_colour(fm, rgb, 0.25 + 0.75 * belief))],
            texts=[fm.TextPrimitive(pose=_pose(fm, d.cx, d.cy, 0.0, 0.1), billboard=True,
                                    font_size=10, scale_invariant=True,
                                    color=_colour(fm, (0.2, 0.2, 0.2)),
                                    text=f"{d.name} {belief:.2f}")])


_HANDLERS = {"pose": Scene._on_pose, "scan": Scene._on_scan, "status": Scene._on_status,
             "stage": Scene._on_stage, "end": Scene._on_end, "door": Scene._on_door}


def _carried_once(by_stage: dict[tuple[int, int], str]) -> list[str]:
    """Operators in stage order, an action carried on over several stages counted once
    (the rule of shared.tools.report.sequences)."""
    seq: list[str] = []
    for sid in sorted(by_stage):
        if not seq or seq[-1] != by_stage[sid]:
            seq.append(by_stage[sid])
    return seq


def _load_world(name: str):
    from shared.core.worldfile import WorldError, load_world

    try:
        return load_world(name)
    except (WorldError, OSError, ValueError):
        return None
