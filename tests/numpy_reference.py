"""The agent's numpy routines as they were before agents stopped importing numpy (issue 18),
kept verbatim as references: tests/unit/test_numpy_free.py checks that the pure-Python
routines of agent.controller, agent.parking and shared.core.model return exactly what
these return, and benchmarks/light_routines.py times both side by side.

`NumpyController` is an `agent.controller.Controller` whose map geometry (walls, ray
casts, obstacles, candidates, waypoint search) is these routines: the controller as it
decided before, for comparing whole command sequences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from agent.behaviours import RAY_ANGLES
from agent.controller import _BODY_MARGIN, _DISC_MARGIN, _LATTICE, _UNEXPECTED, _WALL_MARGIN, Controller
from agent.parking import _SIDE, _STEP, _WALL_WEIGHT, DOOR_CLEAR, PORTAL_CLEAR, ROBOT_CLEAR
from shared.core.actions import FD, Action
from shared.core.model import INF, Model
from shared.core.world import Point, World, wall_segments

_FAR = np.int64(1 << 61)


# ---- shared.core.model ---------------------------------------------------------------

def dist_table(n: int, weights: dict[tuple[int, int], int]) -> np.ndarray:
    """Model.dist as it was: Floyd-Warshall in int64, INF where no path."""
    d = np.full((n, n), _FAR, dtype=np.int64)
    np.fill_diagonal(d, 0)
    for (i, j), w in weights.items():
        if i != j:
            d[i, j] = min(int(d[i, j]), w)
    for k in range(n):
        np.minimum(d, d[:, k, None] + d[None, k, :], out=d)
    d[d >= _FAR] = INF
    return d


def model_table(m: Model) -> np.ndarray:
    return dist_table(m.n, {e: x.weight for e, x in m.edges.items()})


def dmin(dist: np.ndarray, unexplored: frozenset[int], rows=None) -> np.ndarray:
    """Model.dmin as it was, on a table from `dist_table`."""
    n = dist.shape[0] if rows is None else len(rows)
    if not unexplored:
        return np.zeros(n, dtype=np.int64)
    cols = sorted(unexplored)
    sub = dist[:, cols] if rows is None else dist[np.ix_(list(rows), cols)]
    big = np.iinfo(np.int64).max
    m = np.where(sub == INF, big, sub).min(axis=1)
    return np.where(m == big, INF, m)


# ---- agent.controller ----------------------------------------------------------------

def map_walls(world: World) -> np.ndarray:
    return np.array(wall_segments(world), dtype=np.float64).reshape(-1, 2, 2)


def pt_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    ap = p - a
    l2 = np.sum(ab * ab, axis=-1)
    t = np.clip(np.sum(ap * ab, axis=-1) / np.where(l2 > 0.0, l2, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt(np.sum(d * d, axis=-1))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0])


def seg_dist(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    m = np.minimum(np.minimum(pt_seg(a, c, d), pt_seg(b, c, d)),
                   np.minimum(pt_seg(c, a, b), pt_seg(d, a, b)))
    cross = (_cross(c, d, a) * _cross(c, d, b) < 0.0) & (_cross(a, b, c) * _cross(a, b, d) < 0.0)
    return np.where(cross, 0.0, m)


@dataclass(frozen=True, slots=True)
class Obstacles:
    a: np.ndarray  # (M, 2)
    b: np.ndarray  # (M, 2)
    clear: np.ndarray  # (M,)


def plan_path(p, g, obs: Obstacles, candidates: np.ndarray) -> tuple[tuple[float, float], ...]:
    P = np.asarray(p, dtype=np.float64)
    G = np.asarray(g, dtype=np.float64)
    gp = (float(G[0]), float(G[1]))
    if obs.a.shape[0] == 0:
        return (gp,)
    dp = pt_seg(P[None, :], obs.a, obs.b)
    dg = pt_seg(G[None, :], obs.a, obs.b)
    req_p = np.minimum(obs.clear, dp - 1e-3)
    req_g = np.minimum(obs.clear, dg - 1e-3)
    direct = seg_dist(P[None, :], G[None, :], obs.a, obs.b)
    if np.all(direct >= np.minimum(req_p, req_g)):
        return (gp,)
    if candidates.shape[0] == 0:
        return (gp,)
    ok1 = _all_rows(candidates, lambda C: seg_dist(P[None, None, :], C, obs.a[None],
                                                   obs.b[None]) >= req_p[None])
    cand = candidates[ok1]
    if cand.shape[0] == 0:
        return (gp,)
    ok2 = _all_rows(cand, lambda C: seg_dist(C, G[None, None, :], obs.a[None],
                                             obs.b[None]) >= req_g[None])
    cand = cand[ok2]
    if cand.shape[0] == 0:
        return (gp,)
    cost = np.hypot(*(cand - P).T) + np.hypot(*(G - cand).T)
    w = cand[int(np.argmin(cost))]
    return ((float(w[0]), float(w[1])), gp)


_ROWS = 256


def _all_rows(cand: np.ndarray, test) -> np.ndarray:
    return np.concatenate([np.all(test(cand[i:i + _ROWS, None, :]), axis=1)
                           for i in range(0, cand.shape[0], _ROWS)])


def lattice(rects: Sequence[tuple[float, float, float, float]], inset: float) -> np.ndarray:
    pts = []
    for x0, y0, x1, y1 in rects:
        xs = np.arange(math.ceil((x0 + inset) / _LATTICE), math.floor((x1 - inset) / _LATTICE) + 1)
        ys = np.arange(math.ceil((y0 + inset) / _LATTICE), math.floor((y1 - inset) / _LATTICE) + 1)
        if xs.size and ys.size:
            gx, gy = np.meshgrid(xs * _LATTICE, ys * _LATTICE)
            pts.append(np.stack([gx.ravel(), gy.ravel()], axis=1))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def raycast(x: float, y: float, th: float, walls: np.ndarray, reach: float) -> np.ndarray:
    ang = th + np.asarray(RAY_ANGLES)
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    ax, ay = walls[:, 0, 0][None], walls[:, 0, 1][None]
    ex, ey = (walls[:, 1, 0] - walls[:, 0, 0])[None], (walls[:, 1, 1] - walls[:, 0, 1])[None]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # (over: quiet tests)
        t = ((ax - x) * ey - (ay - y) * ex) / den
        u = ((ax - x) * dy - (ay - y) * dx) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (u >= -1e-9) & (u <= 1.0 + 1e-9) & (t <= reach)
    t = np.where(hit, t, np.inf)
    return t.min(axis=1)


def near_obstacles(c: Controller, secs, own) -> Obstacles:
    """Controller._near_obstacles as it was, on controller c's walls, doors and bodies."""
    x0 = min(s.xmin for s in secs) - 1.0
    y0 = min(s.ymin for s in secs) - 1.0
    x1 = max(s.xmax for s in secs) + 1.0
    y1 = max(s.ymax for s in secs) + 1.0
    w = map_walls(c.model.world)
    lo, hi = w.min(axis=1), w.max(axis=1)
    near = (hi[:, 0] >= x0) & (lo[:, 0] <= x1) & (hi[:, 1] >= y0) & (lo[:, 1] <= y1)
    wa, wb = w[near, 0, :], w[near, 1, :]
    near_doors = [d for d in c._doors if d is not own
                  and x0 <= d.c[0] <= x1 and y0 <= d.c[1] <= y1]
    bodies = [b for b in c._bodies if x0 <= b[0] <= x1 and y0 <= b[1] <= y1]
    discs = np.array([d.c for d in near_doors] + bodies, dtype=np.float64).reshape(-1, 2)
    rd = np.array([d.r + _DISC_MARGIN for d in near_doors]
                  + [2 * c.radius + _BODY_MARGIN] * len(bodies), dtype=np.float64)
    clear = np.concatenate([np.full(wa.shape[0], c.radius + _WALL_MARGIN), rd])
    return Obstacles(np.concatenate([wa, discs]), np.concatenate([wb, discs]), clear)


def candidates_for(c: Controller, vertex: int, a: Action) -> np.ndarray:
    """Controller._candidates_for as it was."""
    secs = c._sectors_for(vertex, a)
    if a.op == FD:
        secs = [c.model.sectors[vertex]]
    pts = [lattice([(s.xmin, s.ymin, s.xmax, s.ymax) for s in secs], c.radius)]
    d = c._door
    if d is not None:
        nx, ny = -d.along[1], d.along[0]
        s = np.arange(-1.2, 1.2001, 0.05)
        pts.append(np.stack([d.c[0] + s * nx, d.c[1] + s * ny], axis=1))
    return np.concatenate(pts)


class NumpyController(Controller):
    """The controller with its map geometry as it was (numpy): the same commands before."""

    def __init__(self, model: Model, **kw):
        super().__init__(model, **kw)
        self.np_walls = map_walls(model.world)

    def expected_ranges(self, pose):
        x, y, th = (float(pose[0]), float(pose[1]), float(pose[2]))
        rim = raycast(x, y, th, self.np_walls, self.sensor_range + self.radius) - self.radius
        off = self.radius if self.range_origin == "centre" else 0.0
        return tuple(min(float(r), self.sensor_range) + off for r in rim)

    def _unexpected(self, x, y, th, rim):
        expect = raycast(x, y, th, self.np_walls, self.sensor_range + self.radius) - self.radius
        cap = self.sensor_range - 1e-6
        return tuple(r if (r < cap and r < e - _UNEXPECTED) else math.inf
                     for r, e in zip(rim, expect.tolist()))

    def _obstacles_for(self, vertex, a):
        return near_obstacles(self, self._sectors_for(vertex, a), self._door)

    def _candidates_for(self, vertex, a):
        return candidates_for(self, vertex, a)

    def _start_park(self, vertex, p, park):
        self._park = (float(park[0]), float(park[1]))
        self._goal = self._park
        sec = self.model.sectors[vertex]
        self._obstacles = near_obstacles(self, [sec], None)
        self._candidates = lattice([(sec.xmin, sec.ymin, sec.xmax, sec.ymax)], self.radius)
        self._plan(p)

    def _plan(self, p):
        self._leg_start = (float(p[0]), float(p[1]))
        self._path = plan_path(p, self._goal, self._obstacles, self._candidates)
        self._leg = 0
        self._best = self._remaining(*p)


# ---- agent.parking -------------------------------------------------------------------

def clearance(model: Model, v: int, pts: np.ndarray, r: float, others) -> np.ndarray:
    sec = model.sectors[v]
    x, y = pts[:, 0], pts[:, 1]
    m = np.minimum.reduce([x - sec.xmin, sec.xmax - x, y - sec.ymin, sec.ymax - y]) - r - _SIDE
    for d in model.doors_at[v]:
        m = np.minimum(m, np.hypot(x - d.cx, y - d.cy) - d.radius - r - DOOR_CLEAR)
    for w in model.portals[v]:
        along, across = (x, y) if w.axis == "h" else (y, x)
        gap = np.hypot(np.clip(along, w.lo, w.hi) - along, across - w.at)
        m = np.minimum(m, gap - r - PORTAL_CLEAR)
    for o in others:
        m = np.minimum(m, np.hypot(x - o[0], y - o[1]) - 2 * r - ROBOT_CLEAR)
    return m


def clear(model: Model, v: int, p: Point, r: float, others) -> bool:
    return bool(clearance(model, v, np.array([[p[0], p[1]]]), r, others)[0] >= 0.0)


def choose(model: Model, v: int, p: Point, r: float, others) -> Point | None:
    sec = model.sectors[v]
    xs = np.arange(math.ceil(sec.xmin / _STEP), math.floor(sec.xmax / _STEP) + 1) * _STEP
    ys = np.arange(math.ceil(sec.ymin / _STEP), math.floor(sec.ymax / _STEP) + 1) * _STEP
    if not xs.size or not ys.size:
        return None
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    pts = pts[clearance(model, v, pts, r, others) >= 0.0]
    if not pts.shape[0]:
        return None
    x, y = pts[:, 0], pts[:, 1]
    side = np.minimum.reduce([x - sec.xmin, sec.xmax - x, y - sec.ymin, sec.ymax - y])
    cost = np.hypot(x - p[0], y - p[1]) + _WALL_WEIGHT * side
    key = np.lexsort((y, x, np.round(cost * 1e6)))
    best = pts[key[0]]
    return Point(float(best[0]), float(best[1]))


def park_spots(model: Model, stage, actions, only=None) -> dict[int, Point | None]:
    """agent.parking.park_spots as it was (its _clear and _choose in numpy)."""
    r = model.world.params.robot_diameter / 2.0
    taken = [b.position for b in stage.bodies]
    taken += [m.position for m, a in zip(stage.members, actions) if not a.is_wait]
    waiting = [m for m, a in zip(stage.members, actions) if a.is_wait]
    out: dict[int, Point | None] = {}
    movers = []
    for m in waiting:
        v = model.index[m.vertex]
        others = taken + [o.position for o in waiting if o.robot != m.robot]
        if model.is_door(v) or clear(model, v, m.position, r, others):
            out[m.robot] = None
            taken.append(m.position)
        else:
            movers.append((m, v))
    for m, v in movers:
        if only is not None and only in out:
            break
        spot = choose(model, v, m.position, r, taken)
        out[m.robot] = spot
        taken.append(spot if spot is not None else m.position)
    return out
