"""World files: find them by name or path, parse and validate them into a `World`.

The format is documented in docs/world-format.md. Every problem is reported as a
`WorldIssue` naming the file, the JSON path of the field, what is wrong and what
would be right; `load_world` raises `WorldError` carrying all of them.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from shared.world import Door, Params, Point, RobotStart, Sector, World, shared_wall

__all__ = [
    "FORMAT",
    "VERSION",
    "WorldIssue",
    "WorldError",
    "bundled_worlds",
    "resolve_world",
    "load_world",
    "parse_world",
]

FORMAT = "nashteam-world"
VERSION = 1
ID_RE = re.compile(r"^[a-z0-9_-]{1,64}$")
_GEOM_TOL = 1e-6


@dataclass(frozen=True, slots=True)
class WorldIssue:
    """One problem in a world file."""

    file: str
    path: str
    problem: str
    fix: str

    def __str__(self) -> str:
        return f"{self.file}: {self.path}: {self.problem}; {self.fix}"


class WorldError(Exception):
    """A world file that cannot be used; `issues` lists every problem found."""

    def __init__(self, issues: list[WorldIssue]):
        self.issues = issues
        super().__init__("\n".join(str(i) for i in issues))


def bundled_worlds() -> list[str]:
    """Names of the worlds shipped inside the package."""
    root = resources.files("shared") / "worlds"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def resolve_world(name_or_path: str) -> tuple[str, str]:
    """Return (label, text) of a world given by bundled name or by file path."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.exists() or "/" in name_or_path:
        try:
            return str(p), p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise WorldError([WorldIssue(str(p), "$", "file not found",
                                         "give an existing file or a bundled world name: "
                                         + ", ".join(bundled_worlds()))]) from None
        except (OSError, UnicodeDecodeError) as e:
            raise WorldError([WorldIssue(str(p), "$", f"cannot be read ({e})",
                                         "give a readable UTF-8 JSON file")]) from None
    res = resources.files("shared") / "worlds" / f"{name_or_path}.json"
    if not res.is_file():
        raise WorldError([WorldIssue(name_or_path, "$", "no such bundled world or file",
                                     "use a path to a .json file or one of: "
                                     + ", ".join(bundled_worlds()))])
    return f"{name_or_path} (bundled)", res.read_text(encoding="utf-8")


def load_world(name_or_path: str) -> World:
    """Find, parse and validate a world; raise `WorldError` with every problem."""
    label, text = resolve_world(name_or_path)
    return parse_world(text, label)


def parse_world(text: str, file: str = "<string>") -> World:
    """Parse and validate world JSON text; raise `WorldError` with every problem."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise WorldError([WorldIssue(file, f"line {e.lineno} column {e.colno}",
                                     f"not valid JSON ({e.msg})",
                                     "fix the JSON syntax")]) from None
    return _Parser(file).world(doc)


class _Parser:
    def __init__(self, file: str):
        self.file = file
        self.issues: list[WorldIssue] = []

    def err(self, path: str, problem: str, fix: str) -> None:
        self.issues.append(WorldIssue(self.file, path, problem, fix))

    def fail(self) -> None:
        if self.issues:
            raise WorldError(self.issues)

    # ---- typed field access -------------------------------------------------

    def field(self, obj: dict, key: str, path: str, kind: str, *, required: bool = True,
              default: Any = None) -> Any:
        p = f"{path}.{key}"
        if key not in obj:
            if required:
                self.err(p, "missing", f"add a {kind} field '{key}'")
            return default
        return self.check(obj[key], p, kind)

    def check(self, v: Any, p: str, kind: str) -> Any:
        ok = {
            "number": isinstance(v, (int, float)) and not isinstance(v, bool)
            and (not isinstance(v, float) or math.isfinite(v)),
            "integer": isinstance(v, int) and not isinstance(v, bool),
            "string": isinstance(v, str),
            "object": isinstance(v, dict),
            "array": isinstance(v, list),
        }[kind]
        if not ok:
            self.err(p, f"is {_describe(v)}, not a {kind}", f"make it a {kind}")
            return None
        return float(v) if kind == "number" else v

    def ident(self, obj: dict, key: str, path: str) -> str | None:
        v = self.field(obj, key, path, "string")
        if v is not None and not ID_RE.match(v):
            self.err(f"{path}.{key}", f"id {v!r} is not made of [a-z0-9_-]",
                     "use 1-64 lower-case letters, digits, '_' or '-' (e.g. 'd3-4')")
            return None
        return v

    def point(self, v: Any, p: str) -> Point | None:
        if not (isinstance(v, list) and len(v) == 2):
            self.err(p, f"is {_describe(v)}, not a point", "give [x, y] in metres")
            return None
        x, y = self.check(v[0], f"{p}[0]", "number"), self.check(v[1], f"{p}[1]", "number")
        return None if x is None or y is None else Point(x, y)

    # ---- the document -------------------------------------------------------

    def world(self, doc: Any) -> World:
        if not isinstance(doc, dict):
            self.err("$", f"is {_describe(doc)}, not an object", "the file must be a JSON object")
            self.fail()
        if doc.get("format") != FORMAT:
            self.err("$.format", f"is {doc.get('format')!r}", f"set \"format\": \"{FORMAT}\"")
        version = doc.get("version")
        if version != VERSION:
            self.err("$.version", f"is {version!r}, this program reads version {VERSION}",
                     f"set \"version\": {VERSION} (and convert the file if it is older)")
        known = {"format", "version", "name", "description", "workspace", "parameters",
                 "sectors", "doors", "links", "robots", "goal"}
        for k in doc:
            if k not in known:
                self.err(f"$.{k}", "unknown field", "remove it or fix its spelling: "
                         + ", ".join(sorted(known)))
        name = self.field(doc, "name", "$", "string") or "?"
        description = self.field(doc, "description", "$", "string", required=False, default="")
        ws = self.field(doc, "workspace", "$", "object") or {}
        width = self.field(ws, "width", "$.workspace", "number")
        height = self.field(ws, "height", "$.workspace", "number")
        for k, v in (("width", width), ("height", height)):
            if v is not None and v <= 0:
                self.err(f"$.workspace.{k}", f"is {v:g}", "give a positive size in metres")
        params, door_radius = self.params(doc)
        self.fail()
        sectors = self.sectors(doc, width, height)
        self.fail()
        doors = self.doors(doc, sectors, door_radius)
        links = self.links(doc, sectors)
        robots = self.robots(doc, sectors, doors, params)
        goal = self.goal(doc, sectors)
        self.fail()
        return World(name=name, width=width, height=height, sectors=tuple(sectors.values()),
                     doors=tuple(doors), links=tuple(links), robots=tuple(robots),
                     goal=tuple(goal), params=params, description=description)

    def params(self, doc: dict) -> tuple[Params, float]:
        pr = self.field(doc, "parameters", "$", "object") or {}
        a = self.field(pr, "a", "$.parameters", "number")
        reward = self.field(pr, "R", "$.parameters", "number")
        r = self.field(pr, "door_radius", "$.parameters", "number")
        d = self.field(pr, "robot_diameter", "$.parameters", "number")
        clear = self.field(pr, "portal_clearance", "$.parameters", "number", required=False,
                           default=0.5)
        for key, v, lo in (("a", a, 0.0), ("R", reward, 0.0), ("door_radius", r, 0.0),
                           ("robot_diameter", d, 0.0)):
            if v is not None and not v > lo:
                self.err(f"$.parameters.{key}", f"is {v:g}", "give a positive number")
        if clear is not None and clear < 0:
            self.err("$.parameters.portal_clearance", f"is {clear:g}", "give a number >= 0")
        if r is not None and d is not None and r > 0 and d > 0 and d >= 2 * r:
            self.err("$.parameters.robot_diameter", f"{d:g} m does not fit a door of radius {r:g} m",
                     "make the robot narrower than the door's diameter")
        return Params(a=a or 1.0, reward=reward or 1.0, robot_diameter=d or 0.5,
                      portal_clearance=clear if clear is not None else 0.5), r or 0.5

    def sectors(self, doc: dict, width: float, height: float) -> dict[str, Sector]:
        arr = self.field(doc, "sectors", "$", "array") or []
        if not arr and "sectors" in doc:
            self.err("$.sectors", "is empty", "list at least one sector")
        out: dict[str, Sector] = {}
        for i, s in enumerate(arr):
            p = f"$.sectors[{i}]"
            if self.check(s, p, "object") is None:
                continue
            sid = self.ident(s, "id", p)
            name = self.field(s, "name", p, "string", required=False, default=sid)
            kind = self.field(s, "kind", p, "string", required=False, default="room")
            if kind is not None and kind not in ("room", "corridor"):
                self.err(f"{p}.kind", f"is {kind!r}", "use \"room\" or \"corridor\"")
            rect = self.field(s, "rect", p, "array")
            clutter = self.field(s, "clutter", p, "number", required=False, default=0.0)
            if clutter is not None and not 0.0 <= clutter <= 10.0:
                self.err(f"{p}.clutter", f"is {clutter:g}", "give a clutter coefficient in [0, 10]")
            box = None
            if rect is not None:
                if len(rect) != 4:
                    self.err(f"{p}.rect", f"has {len(rect)} numbers",
                             "give [xmin, ymin, xmax, ymax] in metres")
                else:
                    box = [self.check(v, f"{p}.rect[{k}]", "number") for k, v in enumerate(rect)]
                    if None in box:
                        box = None
                    elif not (box[0] < box[2] and box[1] < box[3]):
                        self.err(f"{p}.rect", f"{rect} is empty or inverted",
                                 "give [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
                        box = None
                    elif (box[0] < -_GEOM_TOL or box[1] < -_GEOM_TOL
                          or box[2] > width + _GEOM_TOL or box[3] > height + _GEOM_TOL):
                        self.err(f"{p}.rect", f"{rect} leaves the {width:g} x {height:g} m workspace",
                                 "keep the sector inside [0, width] x [0, height]")
                        box = None
            if sid is None or box is None or clutter is None:
                continue
            if sid in out:
                self.err(f"{p}.id", f"duplicate sector id {sid!r}", "give every sector its own id")
                continue
            out[sid] = Sector(sid, name or sid, kind or "room", *box, clutter)
        secs = list(out.values())
        for i, a in enumerate(secs):
            for b in secs[i + 1:]:
                ox = min(a.xmax, b.xmax) - max(a.xmin, b.xmin)
                oy = min(a.ymax, b.ymax) - max(a.ymin, b.ymin)
                if ox > _GEOM_TOL and oy > _GEOM_TOL:
                    j = list(out).index(b.id)
                    self.err(f"$.sectors[{j}].rect", f"sector {b.id!r} overlaps sector {a.id!r} "
                             f"by {ox:.3g} x {oy:.3g} m", "make sectors meet only along walls")
        return out

    def doors(self, doc: dict, sectors: dict[str, Sector], default_r: float) -> list[Door]:
        arr = self.field(doc, "doors", "$", "array", required=False, default=[]) or []
        out: list[Door] = []
        seen = set(sectors)
        for i, d in enumerate(arr):
            p = f"$.doors[{i}]"
            if self.check(d, p, "object") is None:
                continue
            did = self.ident(d, "id", p)
            name = self.field(d, "name", p, "string", required=False, default=did)
            c = self.field(d, "centre", p, "array")
            centre = self.point(c, f"{p}.centre") if c is not None else None
            r = self.field(d, "radius", p, "number", required=False, default=default_r)
            o = self.field(d, "open_probability", p, "number")
            if r is not None and r <= 0:
                self.err(f"{p}.radius", f"is {r:g}", "give a positive radius in metres")
                r = None
            if o is not None and not 0.0 < o <= 1.0:
                self.err(f"{p}.open_probability", f"is {o:g}",
                         "give a probability in (0, 1]; a door that is never open is no door")
                o = None
            ss = self.field(d, "sectors", p, "array")
            pair = None
            if ss is not None:
                if len(ss) != 2 or not all(isinstance(x, str) for x in ss):
                    self.err(f"{p}.sectors", f"is {_describe(ss)}",
                             "give the ids of the two sectors the door joins")
                elif ss[0] == ss[1]:
                    self.err(f"{p}.sectors", f"joins {ss[0]!r} to itself", "name two different sectors")
                else:
                    for k, x in enumerate(ss):
                        if x not in sectors:
                            self.err(f"{p}.sectors[{k}]", f"unknown sector {x!r}",
                                     "use one of: " + ", ".join(sectors))
                    if all(x in sectors for x in ss):
                        pair = (ss[0], ss[1])
            if None in (did, centre, r, o, pair):
                continue
            if did in seen:
                self.err(f"{p}.id", f"id {did!r} is already used", "give every sector and door its own id")
                continue
            seen.add(did)
            wall = shared_wall(sectors[pair[0]], sectors[pair[1]])
            if wall is None:
                self.err(f"{p}.sectors", f"sectors {pair[0]!r} and {pair[1]!r} share no wall",
                         "a door must join two sectors that touch along a wall")
                continue
            if not wall.contains(centre, tol=_GEOM_TOL):
                self.err(f"{p}.centre", f"({centre.x:g}, {centre.y:g}) is not on the wall "
                         f"{pair[0]!r} and {pair[1]!r} share ({_wall_text(wall)})",
                         "put the door centre on that wall")
                continue
            along = centre.x if wall.axis == "h" else centre.y
            if along - r < wall.lo - _GEOM_TOL or along + r > wall.hi + _GEOM_TOL:
                self.err(f"{p}.radius", f"the door ({r:g} m) does not fit on its wall "
                         f"({_wall_text(wall)})", "move the door or shrink its radius")
                continue
            out.append(Door(did, name or did, centre.x, centre.y, r, o, pair))
        for i, a in enumerate(out):
            for b in out[i + 1:]:
                gap = math.hypot(a.cx - b.cx, a.cy - b.cy)
                if gap < a.radius + b.radius - _GEOM_TOL:
                    j = next(k for k, d in enumerate(arr) if isinstance(d, dict) and d.get("id") == b.id)
                    self.err(f"$.doors[{j}].centre", f"door {b.id!r} overlaps door {a.id!r} "
                             f"(centres {gap:.3g} m apart)", "keep door discs apart")
        return out

    def links(self, doc: dict, sectors: dict[str, Sector]) -> list[tuple[str, str]]:
        arr = self.field(doc, "links", "$", "array", required=False, default=[]) or []
        out: list[tuple[str, str]] = []
        for i, ln in enumerate(arr):
            p = f"$.links[{i}]"
            if not (isinstance(ln, list) and len(ln) == 2 and all(isinstance(x, str) for x in ln)):
                self.err(p, f"is {_describe(ln)}", "give a link as [sector_id, sector_id]")
                continue
            if any(x not in sectors for x in ln):
                bad = [x for x in ln if x not in sectors]
                self.err(p, f"unknown sector {bad[0]!r}", "use one of: " + ", ".join(sectors))
                continue
            if ln[0] == ln[1]:
                self.err(p, f"links {ln[0]!r} to itself", "name two different sectors")
                continue
            if shared_wall(sectors[ln[0]], sectors[ln[1]]) is None:
                self.err(p, f"sectors {ln[0]!r} and {ln[1]!r} share no wall",
                         "link only sectors that touch along a wall (an open boundary)")
                continue
            pair = (ln[0], ln[1])
            if pair in out or pair[::-1] in out:
                self.err(p, f"duplicate link {ln}", "list each link once (links work both ways)")
                continue
            out.append(pair)
        return out

    def robots(self, doc: dict, sectors: dict[str, Sector], doors: list[Door],
               params: Params) -> list[RobotStart]:
        arr = self.field(doc, "robots", "$", "array", required=False, default=[]) or []
        out: list[RobotStart] = []
        for i, rb in enumerate(arr):
            p = f"$.robots[{i}]"
            if self.check(rb, p, "object") is None:
                continue
            rid = self.field(rb, "id", p, "integer")
            if rid is not None and not 1 <= rid <= 1_000_000:
                self.err(f"{p}.id", f"is {rid}", "give a robot id in 1..1000000")
                rid = None
            start = self.field(rb, "start", p, "string")
            if start is not None and start not in sectors:
                self.err(f"{p}.start", f"unknown sector {start!r}", "use one of: " + ", ".join(sectors))
                start = None
            pos = None
            if "position" in rb and start is not None:
                pos = self.point(rb["position"], f"{p}.position")
                if pos is not None:
                    s = sectors[start]
                    if not s.contains(pos):
                        self.err(f"{p}.position", f"({pos.x:g}, {pos.y:g}) is outside sector {start!r}",
                                 "give a point inside the start sector, or omit it for the centre")
                        pos = None
                    elif any(d.contains(pos) for d in doors):
                        self.err(f"{p}.position", f"({pos.x:g}, {pos.y:g}) is inside a door disc",
                                 "start robots inside a sector, clear of doors")
                        pos = None
                if pos is None:
                    continue
            if rid is None or start is None:
                continue
            if any(r.id == rid for r in out):
                self.err(f"{p}.id", f"duplicate robot id {rid}", "give every robot its own id")
                continue
            out.append(RobotStart(rid, start, pos or sectors[start].centre))
        return sorted(out, key=lambda r: r.id)

    def goal(self, doc: dict, sectors: dict[str, Sector]) -> list[str]:
        g = doc.get("goal", "all")
        if g == "all":
            return list(sectors)
        if not isinstance(g, list) or not g:
            self.err("$.goal", f"is {_describe(g)}", "give \"all\" or a non-empty list of sector ids")
            return []
        out = []
        for i, x in enumerate(g):
            if not isinstance(x, str) or x not in sectors:
                self.err(f"$.goal[{i}]", f"{x!r} is not a sector id",
                         "use one of: " + ", ".join(sectors))
            elif x in out:
                self.err(f"$.goal[{i}]", f"{x!r} is listed twice", "list each goal sector once")
            else:
                out.append(x)
        order = list(sectors)
        return sorted(out, key=order.index)


def _wall_text(w) -> str:
    return (f"y = {w.at:g}, x in [{w.lo:g}, {w.hi:g}]" if w.axis == "h"
            else f"x = {w.at:g}, y in [{w.lo:g}, {w.hi:g}]")


def _describe(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return f"the boolean {str(v).lower()}"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"the string {v!r}" if len(v) < 40 else "a string"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    return "an object"
