"""The world: sectors, doors, links, robots' starts, goal and parameters (pure values).

Frame: metres, x east, y north (y axis up). A sector is an axis-aligned rectangle
[xmin, xmax] x [ymin, ymax]; the paper's top-left corner (x^t, y^t) is (xmin, ymax).
Vertices are numbered in file order, sectors first, then doors; that order is the
canonical order every tie-break uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "Point",
    "Sector",
    "Door",
    "RobotStart",
    "Params",
    "World",
    "Wall",
    "shared_wall",
    "wall_segments",
]


class Point(NamedTuple):
    """A point in the world frame, metres."""

    x: float
    y: float


@dataclass(frozen=True, slots=True)
class Sector:
    """A room or corridor part: a rectangle with a clutter coefficient c_i (eq. 2)."""

    id: str
    name: str
    kind: str
    xmin: float
    ymin: float
    xmax: float
    ymax: float
    clutter: float

    @property
    def centre(self) -> Point:
        """The sector's reference point (x^p, y^p)."""
        return Point((self.xmin + self.xmax) / 2.0, (self.ymin + self.ymax) / 2.0)

    def contains(self, p: Point, margin: float = 0.0) -> bool:
        """Whether p lies in the rectangle grown by margin (boundary included)."""
        return (
            self.xmin - margin <= p[0] <= self.xmax + margin
            and self.ymin - margin <= p[1] <= self.ymax + margin
        )

    @property
    def area(self) -> float:
        return (self.xmax - self.xmin) * (self.ymax - self.ymin)


@dataclass(frozen=True, slots=True)
class Door:
    """A passage between two sectors: a disc of radius r with open probability o_j."""

    id: str
    name: str
    cx: float
    cy: float
    radius: float
    open_probability: float
    sectors: tuple[str, str]

    @property
    def centre(self) -> Point:
        return Point(self.cx, self.cy)

    def contains(self, p: Point, radius: float | None = None) -> bool:
        r = self.radius if radius is None else radius
        return math.hypot(p[0] - self.cx, p[1] - self.cy) <= r


@dataclass(frozen=True, slots=True)
class RobotStart:
    """Where robot `id` starts: a sector and a point in it (the centre unless given)."""

    id: int
    sector: str
    position: Point


@dataclass(frozen=True, slots=True)
class Params:
    """Model parameters: a (door term of eq. 2), R (reward, eq. 8), robot diameter."""

    a: float
    reward: float
    robot_diameter: float
    portal_clearance: float = 0.5


class Wall(NamedTuple):
    """An axis-aligned wall segment shared by two sectors.

    `axis` is "h" for a horizontal wall (y = const, x in [lo, hi]) or "v" for a
    vertical one (x = const, y in [lo, hi]).
    """

    axis: str
    at: float
    lo: float
    hi: float

    def nearest(self, p: Point, clearance: float) -> Point:
        """The point of the wall nearest p, kept `clearance` from its ends."""
        lo, hi = self.span(clearance)
        if self.axis == "h":
            return Point(min(max(p[0], lo), hi), self.at)
        return Point(self.at, min(max(p[1], lo), hi))

    def span(self, clearance: float) -> tuple[float, float]:
        """The part of the wall `clearance` from its ends (its midpoint if too short)."""
        lo, hi = self.lo + clearance, self.hi - clearance
        if lo > hi:
            lo = hi = (self.lo + self.hi) / 2.0
        return lo, hi

    def contains(self, p: Point, tol: float = 1e-9) -> bool:
        along, across = (p[0], p[1]) if self.axis == "h" else (p[1], p[0])
        return abs(across - self.at) <= tol and self.lo - tol <= along <= self.hi + tol


def shared_wall(a: Sector, b: Sector, tol: float = 1e-9) -> Wall | None:
    """The wall segment two sectors share (positive length), or None."""
    for top, bottom in ((a, b), (b, a)):
        if abs(top.ymin - bottom.ymax) <= tol:
            lo, hi = max(a.xmin, b.xmin), min(a.xmax, b.xmax)
            if hi - lo > tol:
                return Wall("h", top.ymin, lo, hi)
    for right, left in ((a, b), (b, a)):
        if abs(right.xmin - left.xmax) <= tol:
            lo, hi = max(a.ymin, b.ymin), min(a.ymax, b.ymax)
            if hi - lo > tol:
                return Wall("v", right.xmin, lo, hi)
    return None


@dataclass(frozen=True, slots=True)
class World:
    """A validated world. Build it with `shared.core.worldfile.load_world`."""

    name: str
    width: float
    height: float
    sectors: tuple[Sector, ...]
    doors: tuple[Door, ...]
    links: tuple[tuple[str, str], ...]
    robots: tuple[RobotStart, ...]
    goal: tuple[str, ...]
    params: Params
    description: str = ""

    def sector(self, sid: str) -> Sector:
        for s in self.sectors:
            if s.id == sid:
                return s
        raise KeyError(sid)

    def door(self, did: str) -> Door:
        for d in self.doors:
            if d.id == did:
                return d
        raise KeyError(did)


def wall_segments(w: World) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Every wall of a world: sector sides minus door gaps (2r) and links, plus the
    workspace's outer wall, as ((x0, y0), (x1, y1)) segments without duplicates.
    Physics builds exactly these; a controller knows them as its map."""
    links = {frozenset(p) for p in w.links}
    segs: list[tuple[str, float, float, float]] = []
    shared: dict[int, list[tuple[str, float, float, float]]] = {i: [] for i in range(len(w.sectors))}
    for i, a in enumerate(w.sectors):
        for j in range(i + 1, len(w.sectors)):
            b = w.sectors[j]
            wall = shared_wall(a, b)
            if wall is None:
                continue
            shared[i].append(tuple(wall))
            shared[j].append(tuple(wall))
            if frozenset((a.id, b.id)) in links:
                continue
            gaps = []
            for d in w.doors:
                if set(d.sectors) == {a.id, b.id}:
                    along = d.cx if wall.axis == "h" else d.cy
                    gaps.append((along - d.radius, along + d.radius))
            for lo, hi in _subtract((wall.lo, wall.hi), gaps):
                segs.append((wall.axis, wall.at, lo, hi))
    for i, s in enumerate(w.sectors):
        for axis, at, lo, hi in _sides(s):
            cover = [(c[2], c[3]) for c in shared[i] if c[0] == axis and abs(c[1] - at) < 1e-9]
            for a, b in _subtract((lo, hi), cover):
                segs.append((axis, at, a, b))
    segs += [("h", 0.0, 0.0, w.width), ("h", w.height, 0.0, w.width),
             ("v", 0.0, 0.0, w.height), ("v", w.width, 0.0, w.height)]
    out = []
    seen = set()
    for axis, at, lo, hi in segs:
        key = (axis, round(at, 9), round(lo, 9), round(hi, 9))
        if key in seen or hi - lo < 1e-9:
            continue
        seen.add(key)
        out.append(((lo, at), (hi, at)) if axis == "h" else ((at, lo), (at, hi)))
    return out


def _sides(s: Sector) -> list[tuple[str, float, float, float]]:
    return [("h", s.ymin, s.xmin, s.xmax), ("h", s.ymax, s.xmin, s.xmax),
            ("v", s.xmin, s.ymin, s.ymax), ("v", s.xmax, s.ymin, s.ymax)]


def _subtract(span: tuple[float, float], holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The parts of interval span not covered by any hole."""
    out = []
    lo, hi = span
    cur = lo
    for a, b in sorted(holes):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b - a > 1e-9]
