"""World files: find them by name or path, parse and validate them into a `World`.

The format is documented in docs/world-format.md. Every problem is reported as a
`WorldIssue` naming the file, the JSON path of the field (`$.doors[3].centre`), what
is wrong and what would be right; `load_world` raises `WorldError` carrying all of
them. Nothing else escapes: unreadable files, binary or non-UTF-8 text, JSON syntax
errors, NaN/Infinity literals and out-of-range numbers all become issues.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Iterator

from shared.core.world import Door, Params, Point, RobotStart, Sector, World, Wall, shared_wall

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
ID_RE = re.compile(r"[a-z0-9_-]{1,64}")
_GEOM_TOL = 1e-6
_MAX_BYTES = 4 * 1024 * 1024  # a world file is a few kB; refuse anything absurd
MAX_METRES = 10_000.0  # largest workspace side accepted
_MAX_ROBOT_ID = 1_000_000

_TOP_KEYS = ("format", "version", "name", "description", "workspace", "parameters",
             "sectors", "doors", "links", "robots", "goal")
_WORKSPACE_KEYS = ("width", "height")
_PARAM_KEYS = ("a", "R", "door_radius", "robot_diameter", "portal_clearance")
_SECTOR_KEYS = ("id", "name", "kind", "rect", "clutter")
_DOOR_KEYS = ("id", "name", "centre", "radius", "open_probability", "sectors")
_ROBOT_KEYS = ("id", "start", "position")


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
    root = resources.files("shared.core") / "worlds"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def resolve_world(name_or_path: str) -> tuple[str, str]:
    """Return (label, text) of a world given by bundled name or by file path."""
    def issue(label: str, problem: str, fix: str) -> WorldError:
        return WorldError([WorldIssue(label, "$", problem, fix)])

    names = ", ".join(bundled_worlds())
    if "\0" in name_or_path or not name_or_path:
        raise issue(repr(name_or_path), "is not a file name", "give a path or one of: " + names)
    p = Path(name_or_path)
    if ID_RE.fullmatch(name_or_path) and not p.is_file():
        res = resources.files("shared.core") / "worlds" / f"{name_or_path}.json"
        if not res.is_file():
            raise issue(name_or_path, "no such bundled world or file",
                        "use a path to a .json file or one of: " + names)
        return f"{name_or_path} (bundled)", _decode(res.read_bytes(), f"{name_or_path} (bundled)")
    label = str(p)
    try:
        if p.is_dir():
            raise issue(label, "is a directory, not a world file", "give a .json file inside it")
        if p.exists() and not p.is_file():
            raise issue(label, "is not a regular file", "give a .json world file")
        with p.open("rb") as f:
            data = f.read(_MAX_BYTES + 1)
    except FileNotFoundError:
        raise issue(label, "file not found",
                    "give an existing file or a bundled world name: " + names) from None
    except PermissionError:
        raise issue(label, "cannot be read (permission denied)",
                    "make the file readable") from None
    except OSError as e:
        raise issue(label, f"cannot be read ({e.strerror or e})",
                    "give a readable JSON file") from None
    if len(data) > _MAX_BYTES:
        raise issue(label, f"is larger than {_MAX_BYTES // (1024 * 1024)} MiB",
                    "a world file is a few kB of JSON; check that this is the right file")
    return label, _decode(data, label)


def _decode(data: bytes, label: str) -> str:
    if b"\0" in data:
        raise WorldError([WorldIssue(label, "$", "is a binary file, not JSON text",
                                     "give a UTF-8 JSON world file")])
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise WorldError([WorldIssue(label, "$", f"is not UTF-8 text (byte 0x{data[e.start]:02x} "
                                     f"at offset {e.start})", "save the file as UTF-8")]) from None
    return text[1:] if text.startswith("\ufeff") else text


def load_world(name_or_path: str) -> World:
    """Find, parse and validate a world; raise `WorldError` with every problem."""
    label, text = resolve_world(name_or_path)
    return parse_world(text, label)


def parse_world(text: str, file: str = "<string>") -> World:
    """Parse and validate world JSON text; raise `WorldError` with every problem."""
    if not text.strip():
        raise WorldError([WorldIssue(file, "$", "is empty",
                                     "write a world object; see docs/world-format.md")])
    try:
        doc = json.loads(text, parse_constant=_constant, parse_float=_float, parse_int=_int,
                         object_pairs_hook=_Object.from_pairs)
    except json.JSONDecodeError as e:
        raise WorldError([WorldIssue(file, f"line {e.lineno} column {e.colno}",
                                     f"not valid JSON ({e.msg})",
                                     "fix the JSON syntax")]) from None
    except RecursionError:
        raise WorldError([WorldIssue(file, "$", "is nested too deeply",
                                     "a world file nests at most a few levels")]) from None
    parser = _Parser(file)
    parser.duplicate_keys(doc, "$")
    return parser.world(doc)


# ---- JSON decoding hooks -----------------------------------------------------


class _BadNumber:
    """A number JSON text holds but a world cannot use (NaN, Infinity, 1e999, 10**5000)."""

    __slots__ = ("text", "why")

    def __init__(self, text: str, why: str):
        self.text = text if len(text) <= 24 else text[:20] + "..."
        self.why = why


class _Object(dict):
    """A JSON object that remembers keys given more than once."""

    dups: tuple[str, ...] = ()

    @classmethod
    def from_pairs(cls, pairs: list[tuple[str, Any]]) -> "_Object":
        obj = cls(pairs)
        if len(obj) != len(pairs):
            seen: set[str] = set()
            obj.dups = tuple(k for k, _ in pairs if k in seen or seen.add(k))
        return obj


def _constant(s: str) -> _BadNumber:
    return _BadNumber(s, "not a number JSON allows")


def _float(s: str) -> float | _BadNumber:
    v = float(s)
    return v if math.isfinite(v) else _BadNumber(s, "out of range")


def _int(s: str) -> int | _BadNumber:
    if len(s.lstrip("-")) > 300:
        return _BadNumber(s, "out of range")
    return int(s)


def _key(path: str, key: str) -> str:
    return f"{path}.{key}" if re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", key) else f"{path}[{json.dumps(key)}]"


# ---- the validator -------------------------------------------------------------


class _Parser:
    def __init__(self, file: str):
        self.file = file
        self.issues: list[WorldIssue] = []
        self.sector_at: dict[str, int] = {}  # sector id -> index in $.sectors
        self.door_ids: set[str] = set()  # every door id given, valid door or not

    def err(self, path: str, problem: str, fix: str) -> None:
        self.issues.append(WorldIssue(self.file, path, problem, fix))

    def unique(self, ident, i: int, p: str, label: str, at: dict, table: str, fix: str) -> bool:
        """Claim `ident` for $.table[i]; False, with an issue naming its first use, if taken."""
        if ident in at:
            shown = repr(ident) if isinstance(ident, str) else str(ident)
            self.err(f"{p}.id", f"{label} {shown} is already used by $.{table}[{at[ident]}]", fix)
            return False
        at[ident] = i
        return True

    def fail(self) -> None:
        if self.issues:
            raise WorldError(self.issues)

    def duplicate_keys(self, v: Any, path: str) -> None:
        if isinstance(v, _Object):
            for k in v.dups:
                self.err(_key(path, k), "is given more than once", "keep one of them")
            for k, x in v.items():
                self.duplicate_keys(x, _key(path, k))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                self.duplicate_keys(x, f"{path}[{i}]")

    def unknown_keys(self, obj: dict, path: str, known: tuple[str, ...]) -> None:
        for k in obj:
            if k not in known:
                self.err(_key(path, k), "is not a known field",
                         "remove it or fix its spelling: " + ", ".join(known))

    # ---- typed field access -------------------------------------------------

    def field(self, obj: dict, key: str, path: str, kind: str, *, required: bool = True,
              default: Any = None) -> Any:
        p = _key(path, key)
        if key not in obj:
            if required:
                self.err(p, "is missing", f"add {_article(kind)} field '{key}'")
            return default
        return self.check(obj[key], p, kind)

    def check(self, v: Any, p: str, kind: str) -> Any:
        if isinstance(v, _BadNumber):
            fix = {"number": "give a finite number", "integer": "give a small whole number"}
            self.err(p, f"is {v.text}, {v.why}", fix.get(kind, f"make it {_article(kind)}"))
            return None
        if kind == "number" and isinstance(v, int) and not isinstance(v, bool) and abs(v) > 1e300:
            self.err(p, "is out of range", "give a finite number")
            return None
        ok = {
            "number": isinstance(v, (int, float)) and not isinstance(v, bool),
            "integer": isinstance(v, int) and not isinstance(v, bool),
            "string": isinstance(v, str),
            "object": isinstance(v, dict),
            "array": isinstance(v, list),
        }[kind]
        if not ok:
            self.err(p, f"is {_describe(v)}, not {_article(kind)}", f"make it {_article(kind)}")
            return None
        return float(v) if kind == "number" else v

    def ident(self, obj: dict, key: str, path: str) -> str | None:
        v = self.field(obj, key, path, "string")
        if v is not None and not ID_RE.fullmatch(v):
            self.err(_key(path, key), f"id {_short(v)} is not 1-64 characters of [a-z0-9_-]",
                     "use lower-case letters, digits, '_' or '-' (e.g. 'd3-4')")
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
            self.err("$", f"is {_describe(doc)}, not an object",
                     "a world file is one JSON object {\"format\": ..., ...}")
            self.fail()
        fmt = doc.get("format")
        if "format" not in doc:
            self.err("$.format", "is missing", f"add \"format\": \"{FORMAT}\"")
        elif fmt != FORMAT:
            self.err("$.format", f"is {_describe(fmt)}", f"set \"format\": \"{FORMAT}\"")
        version = doc.get("version")
        if "version" not in doc:
            self.err("$.version", "is missing", f"add \"version\": {VERSION}")
        elif type(version) is not int or version != VERSION:
            self.err("$.version", f"is {_describe(version)}, this program reads version {VERSION}",
                     f"set \"version\": {VERSION} (and convert the file if it is older)")
        self.unknown_keys(doc, "$", _TOP_KEYS)
        name = self.field(doc, "name", "$", "string")
        if name is not None and not name.strip():
            self.err("$.name", "is empty", "give the world a name")
        description = self.field(doc, "description", "$", "string", required=False, default="")
        ws = self.field(doc, "workspace", "$", "object")
        width = height = None
        if ws is not None:
            self.unknown_keys(ws, "$.workspace", _WORKSPACE_KEYS)
            width = self.field(ws, "width", "$.workspace", "number")
            height = self.field(ws, "height", "$.workspace", "number")
        for k, v in (("width", width), ("height", height)):
            if v is not None and not 0 < v <= MAX_METRES:
                self.err(f"$.workspace.{k}", f"is {v:g}",
                         f"give a positive size in metres, at most {MAX_METRES:g}")
        params, door_radius = self.params(doc)
        self.fail()
        sectors = self.sectors(doc, width, height, params)
        self.fail()
        doors = self.doors(doc, sectors, door_radius, params)
        links = self.links(doc, sectors)
        robots = self.robots(doc, sectors, doors, params)
        goal = self.goal(doc, sectors)
        self.fail()
        return World(name=name, width=width, height=height, sectors=tuple(sectors.values()),
                     doors=tuple(doors), links=tuple(links), robots=tuple(robots),
                     goal=tuple(goal), params=params, description=description)

    def params(self, doc: dict) -> tuple[Params, float]:
        pr = self.field(doc, "parameters", "$", "object")
        if pr is None:
            return Params(a=1.0, reward=1.0, robot_diameter=0.5), 0.5
        self.unknown_keys(pr, "$.parameters", _PARAM_KEYS)
        a = self.field(pr, "a", "$.parameters", "number")
        reward = self.field(pr, "R", "$.parameters", "number")
        r = self.field(pr, "door_radius", "$.parameters", "number")
        d = self.field(pr, "robot_diameter", "$.parameters", "number")
        clear = self.field(pr, "portal_clearance", "$.parameters", "number", required=False,
                           default=0.5)
        for key, v, unit in (("a", a, ""), ("R", reward, ""), ("door_radius", r, " in metres"),
                             ("robot_diameter", d, " in metres")):
            if v is not None and not v > 0:
                self.err(f"$.parameters.{key}", f"is {v:g}", f"give a positive number{unit}")
        for key, v in (("door_radius", r), ("robot_diameter", d), ("portal_clearance", clear)):
            if v is not None and v > MAX_METRES:
                self.err(f"$.parameters.{key}", f"is {v:g} m", f"give at most {MAX_METRES:g} m")
        if clear is not None and clear < 0:
            self.err("$.parameters.portal_clearance", f"is {clear:g}", "give a number >= 0 (metres)")
        if r is not None and d is not None and r > 0 and d > 0 and d >= 2 * r:
            self.err("$.parameters.robot_diameter",
                     f"a robot of {d:g} m does not pass a door of radius {r:g} m",
                     f"make the robot narrower than {2 * r:g} m or the doors wider")
        return Params(a=a or 1.0, reward=reward or 1.0, robot_diameter=d or 0.5,
                      portal_clearance=clear if clear is not None else 0.5), r or 0.5

    def sectors(self, doc: dict, width: float, height: float,
                params: Params) -> dict[str, Sector]:
        arr = self.field(doc, "sectors", "$", "array") or []
        if not arr and "sectors" in doc and isinstance(doc["sectors"], list):
            self.err("$.sectors", "is empty", "list at least one sector")
        out: dict[str, Sector] = {}
        for i, p, s in self.objects(arr, "sectors", _SECTOR_KEYS):
            sid = self.ident(s, "id", p)
            name = self.field(s, "name", p, "string", required=False, default=sid)
            kind = self.field(s, "kind", p, "string", required=False, default="room")
            if kind is not None and kind not in ("room", "corridor"):
                self.err(f"{p}.kind", f"is {_describe(kind)}", "use \"room\" or \"corridor\"")
            rect = self.field(s, "rect", p, "array")
            clutter = self.field(s, "clutter", p, "number", required=False, default=0.0)
            if clutter is not None and not 0.0 <= clutter <= 10.0:
                self.err(f"{p}.clutter", f"is {clutter:g}", "give a clutter coefficient in [0, 10]")
                clutter = None
            box = self.rect(rect, f"{p}.rect", width, height) if rect is not None else None
            if box is not None:
                w, h = box[2] - box[0], box[3] - box[1]
                if min(w, h) < params.robot_diameter:
                    self.err(f"{p}.rect", f"is {w:g} x {h:g} m, too narrow for a robot of "
                             f"{params.robot_diameter:g} m", "make the sector at least as wide "
                             "as a robot in both directions")
                    box = None
            if sid is None or box is None or clutter is None:
                continue
            if not self.unique(sid, i, p, "sector id", self.sector_at, "sectors",
                               "give every sector its own id"):
                continue
            out[sid] = Sector(sid, name or sid, kind or "room", *box, clutter)
        secs = list(out.values())
        for k, a in enumerate(secs):
            for b in secs[k + 1:]:
                ox = min(a.xmax, b.xmax) - max(a.xmin, b.xmin)
                oy = min(a.ymax, b.ymax) - max(a.ymin, b.ymin)
                if ox > _GEOM_TOL and oy > _GEOM_TOL:
                    self.err(f"$.sectors[{self.sector_at[b.id]}].rect",
                             f"sector {b.id!r} overlaps sector {a.id!r} by {ox:.3g} x {oy:.3g} m",
                             "make sectors meet only along walls")
        return out

    def rect(self, rect: list, p: str, width: float, height: float) -> list[float] | None:
        if len(rect) != 4:
            self.err(p, f"has {len(rect)} items, not 4", "give [xmin, ymin, xmax, ymax] in metres")
            return None
        box = [self.check(v, f"{p}[{k}]", "number") for k, v in enumerate(rect)]
        if None in box:
            return None
        text = "[" + ", ".join(f"{v:g}" for v in box) + "]"
        if not (box[0] < box[2] and box[1] < box[3]):
            self.err(p, f"{text} is empty or inverted",
                     "give [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
            return None
        if (box[0] < -_GEOM_TOL or box[1] < -_GEOM_TOL
                or box[2] > width + _GEOM_TOL or box[3] > height + _GEOM_TOL):
            self.err(p, f"{text} leaves the {width:g} x {height:g} m workspace",
                     f"keep the sector inside [0, {width:g}] x [0, {height:g}]")
            return None
        return box

    def objects(self, arr: list, table: str,
                known: tuple[str, ...]) -> Iterator[tuple[int, str, dict]]:
        """(i, path, entry) per object in $.table; other entries and unknown keys become issues."""
        for i, v in enumerate(arr):
            p = f"$.{table}[{i}]"
            if self.check(v, p, "object") is None:
                continue
            self.unknown_keys(v, p, known)
            yield i, p, v

    def doors(self, doc: dict, sectors: dict[str, Sector], default_r: float,
              params: Params) -> list[Door]:
        arr = self.field(doc, "doors", "$", "array", required=False, default=[]) or []
        out: list[Door] = []
        at: dict[str, int] = {}  # door id -> index in $.doors
        for i, p, d in self.objects(arr, "doors", _DOOR_KEYS):
            did = self.ident(d, "id", p)
            name = self.field(d, "name", p, "string", required=False, default=did)
            c = self.field(d, "centre", p, "array")
            centre = self.point(c, f"{p}.centre") if c is not None else None
            r, o = self.door_disc(d, p, default_r, params)
            pair = self.pair(d, p, sectors)
            if did is not None:
                did = self.door_id(did, i, p, at, sectors)
            if None in (did, centre, r, o, pair):
                continue
            if not self.door_placed(p, d, centre, r, pair, sectors):
                continue
            out.append(Door(did, name or did, centre.x, centre.y, r, o, pair))
        self.door_overlaps(out, at)
        return out

    def door_disc(self, d: dict, p: str, default_r: float,
                  params: Params) -> tuple[float | None, float | None]:
        """The door's radius and open probability, each None with an issue if unusable."""
        r = self.field(d, "radius", p, "number", required=False, default=default_r)
        o = self.field(d, "open_probability", p, "number")
        if r is not None and not 0 < r <= MAX_METRES:
            self.err(f"{p}.radius", f"is {r:g}", "give a positive radius in metres")
            r = None
        elif r is not None and params.robot_diameter >= 2 * r:
            self.err(f"{p}.radius", f"a door of radius {r:g} m is too narrow for a robot of "
                     f"{params.robot_diameter:g} m", f"give a radius above "
                     f"{params.robot_diameter / 2:g} m")
            r = None
        if o is not None and not 0.0 < o <= 1.0:
            self.err(f"{p}.open_probability", f"is {o:g}",
                     "give a probability in (0, 1] (a door never open is no door)")
            o = None
        return r, o

    def door_id(self, did: str, i: int, p: str, at: dict[str, int],
                sectors: dict[str, Sector]) -> str | None:
        """Claim `did` for $.doors[i]; None, with an issue, if a sector or door has it."""
        if did in sectors:
            self.err(f"{p}.id", f"id {did!r} is already used by $.sectors[{self.sector_at[did]}]",
                     "give every sector and door its own id")
            return None
        if not self.unique(did, i, p, "door id", at, "doors",
                           "give every sector and door its own id"):
            return None
        self.door_ids.add(did)
        return did

    def door_placed(self, p: str, d: dict, centre: Point, r: float, pair: tuple[str, str],
                    sectors: dict[str, Sector]) -> bool:
        """Whether the door's disc sits on the wall its two sectors share; an issue if not."""
        wall = shared_wall(sectors[pair[0]], sectors[pair[1]])
        if wall is None:
            self.err(f"{p}.sectors", f"sectors {pair[0]!r} and {pair[1]!r} share no wall",
                     "a door must join two sectors that touch along a wall")
            return False
        if not wall.contains(centre, tol=_GEOM_TOL):
            self.err(f"{p}.centre", f"({centre.x:g}, {centre.y:g}) is not on the wall "
                     f"{pair[0]!r} and {pair[1]!r} share ({_wall_text(wall)})",
                     "put the door centre on that wall")
            return False
        return self.door_fits(p, d, centre, r, wall, pair, sectors)

    def door_overlaps(self, doors: list[Door], at: dict[str, int]) -> None:
        """An issue for each door whose disc overlaps an earlier door's."""
        for k, a in enumerate(doors):
            for b in doors[k + 1:]:
                gap = math.hypot(a.cx - b.cx, a.cy - b.cy)
                if gap < a.radius + b.radius - _GEOM_TOL:
                    self.err(f"$.doors[{at[b.id]}].centre", f"door {b.id!r} overlaps door {a.id!r} "
                             f"(centres {gap:.3g} m apart, radii {a.radius:g} + {b.radius:g} m)",
                             "move the doors apart or shrink their radii")

    def pair(self, d: dict, p: str, sectors: dict[str, Sector]) -> tuple[str, str] | None:
        ss = self.field(d, "sectors", p, "array")
        if ss is None:
            return None
        if len(ss) != 2 or not all(isinstance(x, str) for x in ss):
            self.err(f"{p}.sectors", f"is {_describe(ss)}",
                     "give the ids of the two sectors the door joins, [\"s1\", \"s2\"]")
            return None
        if ss[0] == ss[1]:
            self.err(f"{p}.sectors", f"joins {ss[0]!r} to itself", "name two different sectors")
            return None
        ok = True
        for k, x in enumerate(ss):
            if x not in sectors:
                self.err(f"{p}.sectors[{k}]", f"unknown sector {_short(x)}", _one_of(sectors))
                ok = False
        return (ss[0], ss[1]) if ok else None

    def door_fits(self, p: str, d: dict, centre: Point, r: float, wall: Wall,
                  pair: tuple[str, str], sectors: dict[str, Sector]) -> bool:
        where = f"{p}.radius" if "radius" in d else f"{p}.centre"
        along = centre.x if wall.axis == "h" else centre.y
        if along - r < wall.lo - _GEOM_TOL or along + r > wall.hi + _GEOM_TOL:
            self.err(where, f"the door disc (radius {r:g} m at {along:g}) does not fit on its wall "
                     f"({_wall_text(wall)})", "move the door along the wall or shrink its radius")
            return False
        for sid in pair:
            s = sectors[sid]
            depth = s.ymax - s.ymin if wall.axis == "h" else s.xmax - s.xmin
            if depth < r - _GEOM_TOL:
                self.err(where, f"the door disc (radius {r:g} m) pokes through sector {sid!r}, "
                         f"which is only {depth:g} m deep", "shrink the radius or deepen the sector")
                return False
        return True

    def links(self, doc: dict, sectors: dict[str, Sector]) -> list[tuple[str, str]]:
        arr = self.field(doc, "links", "$", "array", required=False, default=[]) or []
        out: list[tuple[str, str]] = []
        for i, ln in enumerate(arr):
            p = f"$.links[{i}]"
            if not (isinstance(ln, list) and len(ln) == 2 and all(isinstance(x, str) for x in ln)):
                self.err(p, f"is {_describe(ln)}", "give a link as [sector_id, sector_id]")
                continue
            bad = [k for k, x in enumerate(ln) if x not in sectors]
            for k in bad:
                self.not_a_sector(f"{p}[{k}]", ln[k], sectors)
            if bad:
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
                k = out.index(pair) if pair in out else out.index(pair[::-1])
                self.err(p, f"repeats the link of $.links[{k}]",
                         "list each link once (links work both ways)")
                continue
            out.append(pair)
        return out

    def robots(self, doc: dict, sectors: dict[str, Sector], doors: list[Door],
               params: Params) -> list[RobotStart]:
        arr = self.field(doc, "robots", "$", "array")
        if arr is not None and not arr:
            self.err("$.robots", "is empty", "list at least one robot")
        out: list[RobotStart] = []
        at: dict[int, int] = {}  # robot id -> index in $.robots
        for i, p, rb in self.objects(arr or [], "robots", _ROBOT_KEYS):
            rid = self.robot_id(rb, i, p, at)
            start = self.field(rb, "start", p, "string")
            if start is not None and start not in sectors:
                self.not_a_sector(f"{p}.start", start, sectors)
                start = None
            pos = None
            if "position" in rb:
                pos = self.point(rb["position"], f"{p}.position")
                if pos is None:
                    continue
            if start is None:
                continue
            robot = self.robot_start(p, rid, sectors[start], pos, doors, params, out)
            if robot is not None:
                out.append(robot)
        return sorted(out, key=lambda r: r.id)

    def robot_id(self, rb: dict, i: int, p: str, at: dict[int, int]) -> int | None:
        """The id of $.robots[i], claimed; None, with an issue, if it is bad or taken."""
        rid = self.field(rb, "id", p, "integer")
        if rid is not None and not 1 <= rid <= _MAX_ROBOT_ID:
            self.err(f"{p}.id", f"is {rid}" if abs(rid) < 10**12 else "is out of range",
                     f"give a robot id in 1..{_MAX_ROBOT_ID}")
            return None
        if rid is not None and not self.unique(rid, i, p, "robot id", at, "robots",
                                               "give every robot its own id"):
            return None
        return rid

    def robot_start(self, p: str, rid: int | None, s: Sector, pos: Point | None,
                    doors: list[Door], params: Params,
                    placed: list[RobotStart]) -> RobotStart | None:
        """Robot rid at pos (default: the centre of s); None, with an issue, if it does not fit."""
        pp = f"{p}.position" if pos is not None else f"{p}.start"
        at_text = f"({pos.x:g}, {pos.y:g})" if pos is not None else f"the centre of {s.id!r}"
        pos = pos or s.centre
        rad = params.robot_diameter / 2.0
        if not s.contains(pos):
            self.err(pp, f"{at_text} is outside sector {s.id!r} ({_rect_text(s)})",
                     "give a point inside the start sector, or omit it for the centre")
            return None
        if not s.contains(pos, -rad + _GEOM_TOL):
            self.err(pp, f"a robot of {params.robot_diameter:g} m at {at_text} crosses the "
                     f"edge of sector {s.id!r} ({_rect_text(s)})",
                     f"keep the point at least {rad:g} m inside the sector")
            return None
        door = next((dr for dr in doors if dr.contains(pos)), None)
        if door is not None:
            self.err(pp, f"{at_text} is inside the disc of door {door.id!r}",
                     "start robots inside a sector, clear of door discs")
            return None
        if rid is None:
            return None
        other = next((r for r in placed if math.hypot(r.position.x - pos.x, r.position.y - pos.y)
                      < params.robot_diameter - _GEOM_TOL), None)
        if other is not None:
            self.err(pp, f"robot {rid} at {at_text} overlaps robot {other.id} at "
                     f"({other.position.x:g}, {other.position.y:g})", f"start robots at least "
                     f"{params.robot_diameter:g} m apart (give a position)")
            return None
        return RobotStart(rid, s.id, pos)

    def not_a_sector(self, path: str, x: str, sectors: dict[str, Sector]) -> None:
        """An issue for `x`, found where a sector id belongs: a door's id or no id at all."""
        what = "a door, not a sector" if x in self.door_ids else "not a sector id"
        self.err(path, f"{_short(x)} is {what}", _one_of(sectors))

    def goal(self, doc: dict, sectors: dict[str, Sector]) -> list[str]:
        g = doc.get("goal", "all")
        if g == "all":
            return list(sectors)
        if not isinstance(g, list) or not g:
            self.err("$.goal", f"is {_describe(g)}",
                     "give \"all\" or a non-empty list of sector ids")
            return []
        out = []
        for i, x in enumerate(g):
            if not isinstance(x, str):
                self.err(f"$.goal[{i}]", f"is {_describe(x)}, not a sector id", _one_of(sectors))
            elif x in self.door_ids:
                self.err(f"$.goal[{i}]", f"{x!r} is a door, not a sector",
                         "goals are sectors to explore; " + _one_of(sectors))
            elif x not in sectors:
                self.err(f"$.goal[{i}]", f"{_short(x)} is not a sector id", _one_of(sectors))
            elif x in out:
                self.err(f"$.goal[{i}]", f"{x!r} is listed twice", "list each goal sector once")
            else:
                out.append(x)
        order = list(sectors)
        return sorted(out, key=order.index)


def _wall_text(w: Wall) -> str:
    return (f"y = {w.at:g}, x in [{w.lo:g}, {w.hi:g}]" if w.axis == "h"
            else f"x = {w.at:g}, y in [{w.lo:g}, {w.hi:g}]")


def _rect_text(s: Sector) -> str:
    return f"[{s.xmin:g}, {s.ymin:g}, {s.xmax:g}, {s.ymax:g}]"


def _one_of(sectors: dict[str, Sector]) -> str:
    ids = list(sectors)
    more = f", ... ({len(ids)} in all)" if len(ids) > 12 else ""
    return "use one of the sector ids: " + ", ".join(ids[:12]) + more


def _article(kind: str) -> str:
    return ("an " if kind[0] in "aeiou" else "a ") + kind


def _short(s: str) -> str:
    return repr(s) if len(s) <= 40 else repr(s[:37] + "...")


def _describe(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, _BadNumber):
        return f"{v.text} ({v.why})"
    if isinstance(v, bool):
        return f"the boolean {str(v).lower()}"
    if isinstance(v, int) and abs(v) >= 10**15:
        return "a huge integer"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"the string {v!r}" if len(v) < 40 else "a string"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    return "an object"
