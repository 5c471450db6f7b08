"""The agent's behaviour-based controller: one operator in, (v, omega) out, 20 Hz.

`Controller.set_operator` starts an operator (FindDoor, TraverseDoor, GoTo, Wait) from
a vertex; `Controller.step` turns the pose and the 8 range readings of one control tick
into a `Command`. It is pure and deterministic: no clock (time is an argument), no
randomness, no I/O; the same calls give the same commands.

How an operator drives (see `agent.behaviours` for the behaviours and profiles):
- Its goal point comes from the reconstruction's termination semantics
  (`Model.end_point`): FindDoor drives at the door centre, TraverseDoor to
  `shared.core.contention.exit_point`, 0.22 m past the disc (along the door's normal, or
  turned off it where a narrow sector or a facing door leaves no room straight on, so
  the localisation reports the sector), GoTo at the portal and 0.15 m on across it.
- The straight line from where the robot is to that point is the planned path whenever
  it keeps `robot radius + 0.05` m from every known wall (the map's sector walls with
  their door gaps) and `r + 0.08` m from every other door's centre (entering a foreign
  door disc would change the robot's vertex). Otherwise the path goes through the one
  waypoint that makes it shortest while clear (a 0.1 m lattice over the operator's
  sectors plus the door's centre line): this is how a door is approached and passed
  aligned with it. Goal seeking pursues the planned legs (turning in place first when
  the heading error is large), so a free drive is the planner's straight line.
- Avoidance and wall following react to obstacles the map does not explain.
- Wait with a parking spot (agent.parking) drives there (state stays "idle", nothing
  finishes) and stops; robots that left the team (`bodies`) are obstacles the planned
  path keeps clear of, as far as the known walls are.
- Done the first tick `vertex == target`; failed "timeout" when the remaining path
  length has not dropped by 0.05 m for `progress_timeout` s; failed "door closed" when
  the front rays see an obstacle on the gap of the operator's door within 1.3 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from agent.behaviours import (N_RAYS, PROFILES, RAY_ANGLES, Profile, Situation, arbitrate,
                              heading_error, turning_phase)
from shared.core.actions import FD, GT, TD, WAIT, Action
from shared.core.contention import DISC_CLEAR, WALL_CLEAR, exit_point
from shared.core.model import Model
from shared.core.world import Sector, World, shared_wall, wall_segments

__all__ = ["Command", "Controller", "RUNNING", "DONE", "FAILED", "IDLE", "map_walls",
           "RANGE_ORIGINS"]

RUNNING, DONE, FAILED, IDLE = "running", "done", "failed", "idle"
RANGE_ORIGINS = ("rim", "centre")

_WALL_MARGIN = WALL_CLEAR  # m beyond the robot radius kept from known walls
_DISC_MARGIN = DISC_CLEAR  # m beyond r kept from foreign door centres
_TD_BEYOND = 0.12  # m beyond r + hysteresis a TraverseDoor drives
_GT_BEYOND = 0.15  # m beyond the portal a GoTo drives
_LOOKAHEAD = 0.5  # m, goal seeking's pursuit look-ahead
_LOOKAHEAD_DOOR = 0.25  # m, the door passage's
_WAYPOINT_REACHED = 0.1  # m
_REPLAN_OFF = 0.3  # m off the planned leg that makes the path be planned again
_PROGRESS = 0.05  # m of progress that resets the progress timer
_UNEXPECTED = 0.1  # m shorter than the map's prediction makes a reading unexpected
_CLOSED_REACH = 1.3  # m from the door centre within which a closed door is judged
_CLOSED_ON_GAP = 0.08  # m: a hit this near the gap segment is on the door
_CLOSED_TICKS = 2  # consecutive ticks that confirm a closed door
_LATTICE = 0.1  # m
_BODY_MARGIN = 0.1  # m beyond a robot diameter kept from a body's centre
_PARKED = 0.06  # m from its spot at which a parking robot stops


@dataclass(frozen=True)
class Command:
    """One control tick's answer: set-points and the operator's state.

    state is "running", "done" (the first tick the target vertex is reached, and every
    tick after until a new operator), "failed" (reason "timeout" or "door closed",
    door = the door's id when one was found closed) or "idle" (Wait, or no operator).
    """

    vel: float
    omega: float
    state: str
    reason: str = ""
    door: str = ""


# ---- map geometry -------------------------------------------------------------
#
# Pure Python (no numpy in an agent: issue 18). Every distance and ray below is the same
# sequence of IEEE float64 operations the numpy broadcasts these replaced performed, so it
# returns the same floats bit for bit (tests/unit/test_numpy_free.py checks it against
# those, kept in tests/numpy_reference.py); hypot is libm's through abs(complex), as
# numpy's np.hypot is. The searches are pruned where a pruned test provably cannot change
# the answer.

Segment = tuple[tuple[float, float], tuple[float, float]]


def map_walls(world: World) -> tuple[Segment, ...]:
    """The known walls: the same segments physics builds (`wall_segments`)."""
    return tuple(((float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
                 for a, b in wall_segments(world))


def _pt_seg(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from point p to segment ab."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    l2 = abx * abx + aby * aby
    t = (apx * abx + apy * aby) / (l2 if l2 > 0.0 else 1.0)
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    dx, dy = apx - t * abx, apy - t * aby
    return math.sqrt(dx * dx + dy * dy)


def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


def _crossing(ax, ay, bx, by, cx, cy, dx, dy) -> bool:
    """Whether segments ab and cd properly cross."""
    return (_cross(cx, cy, dx, dy, ax, ay) * _cross(cx, cy, dx, dy, bx, by) < 0.0
            and _cross(ax, ay, bx, by, cx, cy) * _cross(ax, ay, bx, by, dx, dy) < 0.0)


def seg_dist(a, b, c, d) -> float:
    """Distance between segments ab and cd, 0 where they cross."""
    (ax, ay), (bx, by), (cx, cy), (dx, dy) = a, b, c, d
    if _crossing(ax, ay, bx, by, cx, cy, dx, dy):
        return 0.0
    return min(min(_pt_seg(ax, ay, cx, cy, dx, dy), _pt_seg(bx, by, cx, cy, dx, dy)),
               min(_pt_seg(cx, cy, ax, ay, bx, by), _pt_seg(dx, dy, ax, ay, bx, by)))


@dataclass(frozen=True, slots=True)
class _Obstacles:
    """Segments (discs are zero-length segments) and the clearance each must be kept."""

    a: tuple[tuple[float, float], ...]
    b: tuple[tuple[float, float], ...]
    clear: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class _Candidates:
    """Waypoint candidates in their order: each lattice row by row (x fastest), then
    the extra points (a door's centre line)."""

    grids: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]  # (xs, ys) per rect
    extra: tuple[tuple[float, float], ...] = ()

    def __len__(self) -> int:
        return sum(len(xs) * len(ys) for xs, ys in self.grids) + len(self.extra)

    def points(self):
        for xs, ys in self.grids:
            for y in ys:
                for x in xs:
                    yield x, y
        yield from self.extra

    def costs(self, px: float, py: float, gx: float, gy: float) -> list[float]:
        """Per candidate c, in order: |c - p| + |g - c| (the length of the path via c).
        abs(complex) is libm's hypot, the one np.hypot calls (math.hypot rounds otherwise)."""
        out: list[float] = []
        for xs, ys in self.grids:
            for y in ys:
                ap, ag = y - py, gy - y
                out += [abs(complex(x - px, ap)) + abs(complex(gx - x, ag)) for x in xs]
        out += [abs(complex(x - px, y - py)) + abs(complex(gx - x, gy - y))
                for x, y in self.extra]
        return out

    def point(self, i: int) -> tuple[float, float]:
        for xs, ys in self.grids:
            k = len(xs) * len(ys)
            if i < k:
                return xs[i % len(xs)], ys[i // len(xs)]
            i -= k
        return self.extra[i]


_BOX = 1e-9  # m: a bounding-box gap this much beyond a clearance keeps it, rounding aside


class _Leg:
    """One leg's clearance tests against the obstacles, failing ones first."""

    def __init__(self, obs: _Obstacles, req: list[float]):
        # a clearance <= 0 always holds (a distance is >= 0): those obstacles are left out
        self.tests = [(a[0], a[1], b[0], b[1], min(a[0], b[0]), max(a[0], b[0]),
                       min(a[1], b[1]), max(a[1], b[1]), _kind(a, b), r)
                      for a, b, r in zip(obs.a, obs.b, req) if r > 0.0]

    def clear(self, px: float, py: float, qx: float, qy: float, skip_p: bool = False,
              skip_q: bool = False) -> bool:
        """Whether seg_dist(pq, obstacle) >= its clearance r for every obstacle.

        skip_p / skip_q: p's (q's) own distance from every obstacle is above its r
        (the clearances were derived from it). Exact shortcuts: a disc never crosses a
        leg; boxes more than r + _BOX apart put every distance above r, and an
        axis-aligned wall's crossing test is exact in sign, so it never crosses a leg
        whose box is apart from it. A failing obstacle moves to the front."""
        lox, hix = (px, qx) if px <= qx else (qx, px)
        loy, hiy = (py, qy) if py <= qy else (qy, py)
        tests = self.tests
        for k, (ax, ay, bx, by, ox0, ox1, oy0, oy1, kind, r) in enumerate(tests):
            if kind == _OBLIQUE and _crossing(px, py, qx, qy, ax, ay, bx, by):
                ok = False
            elif (ox0 - hix > r + _BOX or lox - ox1 > r + _BOX
                  or oy0 - hiy > r + _BOX or loy - oy1 > r + _BOX):
                continue
            elif kind == _AXIS and _crossing(px, py, qx, qy, ax, ay, bx, by):
                ok = False
            else:
                ok = ((skip_p or _pt_seg(px, py, ax, ay, bx, by) >= r)
                      and (skip_q or _pt_seg(qx, qy, ax, ay, bx, by) >= r)
                      and _pt_seg(ax, ay, px, py, qx, qy) >= r
                      and (kind == _DISC or _pt_seg(bx, by, px, py, qx, qy) >= r))
            if not ok:
                if k:
                    tests.insert(0, tests.pop(k))
                return False
        return True


_DISC, _AXIS, _OBLIQUE = 0, 1, 2


def _kind(a, b) -> int:
    if a == b:
        return _DISC
    return _AXIS if a[0] == b[0] or a[1] == b[1] else _OBLIQUE


def plan_path(p, g, obs: _Obstacles, candidates: _Candidates) -> tuple[tuple[float, float], ...]:
    """The planned path from p to g: (g,) when the straight line is clear, else the
    shortest clear path through one candidate waypoint (the first candidate of least
    length on ties), else (g,) (reactive fallback).

    A leg must keep each obstacle's clearance, or as much as its end at p or g already
    has (a robot already close to something may leave it). Candidates are tried in order
    of path length, so the first clear one is the answer.
    """
    px, py, gx, gy = float(p[0]), float(p[1]), float(g[0]), float(g[1])
    gp = (gx, gy)
    if not obs.clear:
        return (gp,)
    req_p = [min(c, _pt_seg(px, py, a[0], a[1], b[0], b[1]) - 1e-3)
             for a, b, c in zip(obs.a, obs.b, obs.clear)]
    req_g = [min(c, _pt_seg(gx, gy, a[0], a[1], b[0], b[1]) - 1e-3)
             for a, b, c in zip(obs.a, obs.b, obs.clear)]
    if _Leg(obs, [min(rp, rg) for rp, rg in zip(req_p, req_g)]).clear(px, py, gx, gy, True, True):
        return (gp,)
    if not len(candidates):
        return (gp,)
    first, second = _Leg(obs, req_p), _Leg(obs, req_g)
    cost = candidates.costs(px, py, gx, gy)
    for i in sorted(range(len(cost)), key=cost.__getitem__):  # stable: lower index on ties
        cx, cy = candidates.point(i)
        if first.clear(px, py, cx, cy, skip_p=True) and second.clear(cx, cy, gx, gy, skip_q=True):
            return ((cx, cy), gp)
    return (gp,)


def _lattice(rects: Sequence[tuple[float, float, float, float]], inset: float) -> _Candidates:
    grids = []
    for x0, y0, x1, y1 in rects:
        xs = tuple(k * _LATTICE for k in range(math.ceil((x0 + inset) / _LATTICE),
                                               math.floor((x1 - inset) / _LATTICE) + 1))
        ys = tuple(k * _LATTICE for k in range(math.ceil((y0 + inset) / _LATTICE),
                                               math.floor((y1 - inset) / _LATTICE) + 1))
        if xs and ys:
            grids.append((xs, ys))
    return _Candidates(tuple(grids))


def _arange(start: float, stop: float, step: float) -> tuple[float, ...]:
    """numpy.arange(start, stop, step) for floats: start, start + step, then start + i * delta
    with delta = (start + step) - start, as numpy fills it."""
    n = max(0, math.ceil((stop - start) / step))
    if n <= 2:
        return (start, start + step)[:n]
    delta = (start + step) - start
    return (start, start + step) + tuple(start + i * delta for i in range(2, n))


_DOOR_LINE = _arange(-1.2, 1.2001, 0.05)  # offsets along a door's normal (candidates)


class _Rays:
    """The 8 rays of a control tick against the known walls: per ray the least t <= reach
    at which (x, y) + t (cos a, sin a) meets a wall (inf if none), the hit test of the
    numpy ray cast this replaced, in the same floats.

    Pruned exactly: for a ray at least 1e-6 off both axes, the computed t of a hit on an
    axis-aligned wall is at least the wall's distance from the ray's origin less
    _MARGIN (the formula's rounding, for coordinates up to km). So per cell of 0.5 m the
    axis-aligned walls are sorted by their distance from the cell, and a ray stops at
    the first one whose distance less _MARGIN is beyond its nearest hit so far; walls
    further than the reach are not in the cell at all. A ray nearer an axis is tested
    against every wall, and so is every wall that is not axis-aligned."""

    _CELL = 0.5  # m, a power of two: the cells' bounds are exact
    _MARGIN = 1e-5  # m
    _CACHE = 32  # cells kept (the robot moves 2.5 cm a tick)

    def __init__(self, walls: Sequence[Segment], reach: float):
        self.reach = reach
        axis, other, self._box = [], [], []
        for (ax, ay), (bx, by) in walls:
            ex, ey = bx - ax, by - ay
            if ex == 0.0 and ey == 0.0:
                continue  # a zero-length wall is never hit (the determinant is 0)
            if ex == 0.0 or ey == 0.0:
                axis.append((ax, ay, ex, ey))
                self._box.append((min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)))
            else:
                other.append((-math.inf, ax, ay, ex, ey))
        self._axis = tuple(axis)
        self._other = tuple(other)
        self._every = tuple((-math.inf,) + w for w in axis) + self._other
        self._cells: dict[tuple[int, int], tuple] = {}

    def _cell(self, key: tuple[int, int]) -> tuple:
        c = self._CELL
        x0, y0 = key[0] * c, key[1] * c
        x1, y1 = x0 + c, y0 + c
        near = []
        for (lx, hx, ly, hy), w in zip(self._box, self._axis):
            gx = max(0.0, lx - x1, x0 - hx)
            gy = max(0.0, ly - y1, y0 - hy)
            bound = math.sqrt(gx * gx + gy * gy) - self._MARGIN
            if bound <= self.reach:
                near.append((bound,) + w)
        near.sort()
        cell = tuple(near)
        if len(self._cells) >= self._CACHE:
            del self._cells[next(iter(self._cells))]
        self._cells[key] = cell
        return cell

    def cast(self, x: float, y: float, th: float) -> tuple[float, ...]:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
            return (math.inf,) * N_RAYS  # as before: no hit test holds with inf or nan
        key = (math.floor(x / self._CELL), math.floor(y / self._CELL))
        cell = self._cells.get(key)
        if cell is None:  # (an empty cell is a cell too)
            cell = self._cell(key)
        reach, other, every = self.reach, self._other, self._every
        out = []
        for k in range(N_RAYS):
            ang = th + RAY_ANGLES[k]
            dx, dy = math.cos(ang), math.sin(ang)
            if -1e-6 < dx < 1e-6 or -1e-6 < dy < 1e-6:
                out.append(_first_hit(x, y, dx, dy, every, reach, math.inf))
            else:
                best = _first_hit(x, y, dx, dy, other, reach, math.inf) if other else math.inf
                out.append(_first_hit(x, y, dx, dy, cell, reach, best))
        return tuple(out)


def _first_hit(x, y, dx, dy, walls, reach: float, best: float) -> float:
    """min(best, the least t <= reach of a hit on `walls`), walls as (bound, ax, ay, ex,
    ey) in order of bound: it stops at the first bound beyond the best hit."""
    for bound, ax, ay, ex, ey in walls:
        if bound > best:
            break
        den = dx * ey - dy * ex
        if den > 1e-12 or den < -1e-12:
            qx, qy = ax - x, ay - y
            t = (qx * ey - qy * ex) / den
            if 0.0 <= t <= reach and t < best:
                u = (qx * dy - qy * dx) / den
                if -1e-9 <= u <= 1.0 + 1e-9:
                    best = t
    return best


# ---- the controller -----------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _Door:
    id: str
    c: tuple[float, float]
    along: tuple[float, float]  # unit vector along the wall
    r: float


class Controller:
    """Executes one operator at a time from pose and 8 range readings; see the module doc.

    range_origin: "rim" (ranges from the robot's rim, as `worldsim.physics` measures
    them) or "centre". sensor_range: the readings' cap (m). max_alpha: the angular
    acceleration (rad/s^2) the heading control plans its braking with.
    """

    def __init__(self, model: Model, max_speed: float = 0.5, max_omega: float = 2.0,
                 progress_timeout: float = 8.0, range_origin: str = "rim",
                 sensor_range: float = 4.0, max_alpha: float = 3.0):
        if range_origin not in RANGE_ORIGINS:
            raise ValueError(f"range_origin must be one of {RANGE_ORIGINS}, not {range_origin!r}")
        if max_speed <= 0 or max_omega <= 0 or progress_timeout <= 0:
            raise ValueError("max_speed, max_omega and progress_timeout must be positive")
        self.model = model
        self.max_speed = float(max_speed)
        self.max_omega = float(max_omega)
        self.progress_timeout = float(progress_timeout)
        self.range_origin = range_origin
        self.sensor_range = float(sensor_range)
        self.max_alpha = float(max_alpha)
        world = model.world
        self.radius = world.params.robot_diameter / 2.0
        self.walls = map_walls(world)
        self._rays = _Rays(self.walls, self.sensor_range + self.radius)
        self._doors = tuple(self._door_geom(model, j) for j in range(len(world.doors)))
        self._bodies: tuple[tuple[float, float], ...] = ()
        self._goal: tuple[float, float] | None = None  # the running operator's, or the last one's
        self._reset(None, WAIT, (0.0, 0.0, 0.0), 0.0)

    # ---- public API -----------------------------------------------------------

    @property
    def action(self) -> Action:
        return self._action

    @property
    def state(self) -> str:
        return self._state

    @property
    def path(self) -> tuple[tuple[float, float], ...]:
        """The planned path: the leg's start, then its waypoints, the goal point last."""
        return (self._leg_start,) + self._path[self._leg:]

    def set_operator(self, vertex: int, action: Action, pose: tuple[float, float, float],
                     t: float, park: tuple[float, float] | None = None,
                     bodies: Sequence[tuple[float, float]] = ()) -> None:
        """Start executing `action` from `vertex`; the same action while running carries on.

        park: with Wait, the spot to stand at (None: stay); bodies: centres of robots that
        left the team, kept clear of like walls."""
        if action == self._action and vertex == self._vertex and self._state == RUNNING:
            return
        if not action.is_wait and action not in self.model.actions(vertex):
            raise ValueError(f"{action} is not admissible in vertex {self.model.ids[vertex]}")
        self._bodies = tuple((float(b[0]), float(b[1])) for b in bodies)
        self._reset(vertex, action, pose, t, park)

    def expected_ranges(self, pose: tuple[float, float, float]) -> tuple[float, ...]:
        """The 8 readings (in this controller's range origin) the known walls alone give."""
        x, y, th = (float(pose[0]), float(pose[1]), float(pose[2]))
        off = self.radius if self.range_origin == "centre" else 0.0
        return tuple(min(t - self.radius, self.sensor_range) + off
                     for t in self._rays.cast(x, y, th))

    def step(self, t: float, pose: tuple[float, float, float], ranges: Sequence[float],
             vertex: int | None) -> Command:
        """One control tick: the set-points for this pose and scan, and the operator's state."""
        if len(ranges) != N_RAYS:
            raise ValueError(f"expected {N_RAYS} ranges, got {len(ranges)}")
        a = self._action
        if self._state in (DONE, FAILED):
            return Command(0.0, 0.0, self._state, self._reason, self._failed_door)
        x, y, th = (float(pose[0]), float(pose[1]), float(pose[2]))
        if a.is_wait or self._vertex is None:
            if self._park is None:
                return Command(0.0, 0.0, IDLE)
            return self._park_step(t, x, y, th, ranges)
        if vertex == a.target:
            self._state = DONE
            return Command(0.0, 0.0, DONE)
        rim = self._rim(ranges)
        unexpected = self._unexpected(x, y, th, rim)
        prof = PROFILES[a.op]
        closed = self._closed_door(x, y, th, rim, unexpected, prof)
        if closed:
            return self._fail("door closed", closed)
        self._follow_path(x, y)
        remaining = self._remaining(x, y)
        if remaining < self._best - _PROGRESS:
            self._best, self._t_best = remaining, t
        elif t - self._t_best > self.progress_timeout:
            return self._fail("timeout", "")
        vel, omega = self._drive(t, x, y, th, rim, unexpected, prof, remaining)
        return Command(vel, omega, RUNNING)

    def _park_step(self, t: float, x: float, y: float, th: float, ranges) -> Command:
        """Drive to the parking spot like a GoTo without wall following; give up where
        no progress is made (the spot is taken or out of reach): a Wait never fails."""
        if math.hypot(self._park[0] - x, self._park[1] - y) <= _PARKED:
            self._park = None
            return Command(0.0, 0.0, IDLE)
        rim = self._rim(ranges)
        unexpected = self._unexpected(x, y, th, rim)
        self._follow_path(x, y)
        remaining = self._remaining(x, y)
        if remaining < self._best - _PROGRESS:
            self._best, self._t_best = remaining, t
        elif t - self._t_best > 0.5 * self.progress_timeout:
            self._park = None
            return Command(0.0, 0.0, IDLE)
        vel, omega = self._drive(t, x, y, th, rim, unexpected, PROFILES[GT], remaining)
        return Command(vel, omega, IDLE)

    def _drive(self, t, x, y, th, rim, unexpected, prof: Profile, remaining: float):
        """(v, omega) of one tick of driving the planned path: the arbitrated behaviours."""
        self._update_escape(t, x, y, th, rim, remaining, prof)
        target = self._pursuit(x, y, _LOOKAHEAD)
        err = heading_error((x, y, th), target)
        self._turning = turning_phase(self._turning, err)
        sit = Situation(
            pose=(x, y, th), ranges=rim, unexpected=unexpected, target=target,
            target_door=self._pursuit(x, y, _LOOKAHEAD_DOOR), final=self._path[-1],
            near_door=self._near_door(x, y, prof), halt=False, escape=self._escape,
            side=self._side, turning=self._turning, max_speed=self.max_speed,
            max_omega=self.max_omega * prof.omega, max_alpha=self.max_alpha)
        vote = arbitrate(sit, prof)
        self.last_vote = vote
        vel = min(max(vote.vel, -0.1 * self.max_speed), self.max_speed)
        omega = min(max(vote.omega, -self.max_omega), self.max_omega)
        return vel, omega

    # ---- operator set-up ------------------------------------------------------

    def _reset(self, vertex, action: Action, pose, t: float, park=None) -> None:
        self._vertex = vertex
        self._action = action
        self._park = None
        self._state = IDLE if action.is_wait or vertex is None else RUNNING
        self._reason = ""
        self._failed_door = ""
        self._closed_count = 0
        self._escape = False
        self._side = 1
        self._escape_since = 0.0
        self._escape_from = math.inf
        self._turning = False
        self._t_best = t
        self.last_vote = None
        p = (float(pose[0]), float(pose[1]))
        self._door = None
        self._leg_start = p
        self._path: tuple[tuple[float, float], ...] = (p,)
        self._leg = 0
        if self._state != RUNNING:
            self._best = 0.0
            if park is not None and vertex is not None:
                self._start_park(vertex, p, park)
            return
        m = self.model
        if action.op == FD:
            self._door = self._doors[action.target - m.n_sectors]
        elif action.op == TD:
            self._door = self._doors[vertex - m.n_sectors]
        self._goal = self._goal_point(vertex, action, p)
        self._obstacles = self._obstacles_for(vertex, action)
        self._candidates = self._candidates_for(vertex, action)
        self._plan(p)

    def _start_park(self, vertex: int, p, park) -> None:
        """Drive to the spot: in the robot's sector, or out of the door it stands in
        (`agent.parking`: a door believed closed) to its side."""
        m = self.model
        self._park = (float(park[0]), float(park[1]))
        self._goal = self._park
        own = self._doors[vertex - m.n_sectors] if m.is_door(vertex) else None
        secs = ([m.world.sector(sid) for sid in m.door_of(vertex).sectors] if own is not None
                else [m.sectors[vertex]])
        self._obstacles = self._near_obstacles(secs, own)
        self._candidates = _lattice([(s.xmin, s.ymin, s.xmax, s.ymax) for s in secs], self.radius)
        self._plan(p)

    def _goal_point(self, vertex: int, a: Action, p) -> tuple[float, float]:
        m = self.model
        if a.op == FD:
            return self._door.c
        end = m.end_point(vertex, a, p)
        if a.op == TD:  # beyond the disc and its hysteresis, slid (or turned) clear of bodies
            pt = exit_point(m, vertex, a.target, self._bodies, toward=self._goal)
            if pt is not None:
                return pt
            d = self._door
            k = (d.r + m.hysteresis + _TD_BEYOND) / d.r
            return (d.c[0] + (end[0] - d.c[0]) * k, d.c[1] + (end[1] - d.c[1]) * k)
        dx, dy = end[0] - p[0], end[1] - p[1]
        L = math.hypot(dx, dy)
        if L < 1e-6:  # on the portal already: go straight across the shared wall
            wall = m._walls[(vertex, a.target)]
            s2 = m.sectors[a.target].centre
            if wall.axis == "h":
                dx, dy, L = 0.0, math.copysign(1.0, s2.y - wall.at), 1.0
            else:
                dx, dy, L = math.copysign(1.0, s2.x - wall.at), 0.0, 1.0
        return (end[0] + _GT_BEYOND * dx / L, end[1] + _GT_BEYOND * dy / L)

    def _sectors_for(self, vertex: int, a: Action) -> list[Sector]:
        m = self.model
        if a.op == GT:
            return [m.sectors[vertex], m.sectors[a.target]]
        d = m.doors[self._doors.index(self._door)]
        return [m.world.sector(sid) for sid in d.sectors]

    def _obstacles_for(self, vertex: int, a: Action) -> _Obstacles:
        return self._near_obstacles(self._sectors_for(vertex, a), self._door)

    def _near_obstacles(self, secs: list[Sector], own) -> _Obstacles:
        """Known walls, foreign door discs and bodies around `secs` (1 m margin)."""
        x0 = min(s.xmin for s in secs) - 1.0
        y0 = min(s.ymin for s in secs) - 1.0
        x1 = max(s.xmax for s in secs) + 1.0
        y1 = max(s.ymax for s in secs) + 1.0
        walls = [(a, b) for a, b in self.walls
                 if max(a[0], b[0]) >= x0 and min(a[0], b[0]) <= x1
                 and max(a[1], b[1]) >= y0 and min(a[1], b[1]) <= y1]
        near_doors = [d for d in self._doors if d is not own
                      and x0 <= d.c[0] <= x1 and y0 <= d.c[1] <= y1]
        bodies = [b for b in self._bodies if x0 <= b[0] <= x1 and y0 <= b[1] <= y1]
        discs = [d.c for d in near_doors] + bodies
        clear = ([self.radius + _WALL_MARGIN] * len(walls)
                 + [d.r + _DISC_MARGIN for d in near_doors]
                 + [2 * self.radius + _BODY_MARGIN] * len(bodies))
        return _Obstacles(tuple(a for a, _ in walls) + tuple(discs),
                          tuple(b for _, b in walls) + tuple(discs), tuple(clear))

    def _candidates_for(self, vertex: int, a: Action) -> _Candidates:
        secs = self._sectors_for(vertex, a)
        if a.op == FD:
            secs = [self.model.sectors[vertex]]
        pts = _lattice([(s.xmin, s.ymin, s.xmax, s.ymax) for s in secs], self.radius)
        d = self._door
        if d is None:
            return pts
        nx, ny = -d.along[1], d.along[0]  # the door's centre line, both sides
        return _Candidates(pts.grids, tuple((d.c[0] + s * nx, d.c[1] + s * ny)
                                            for s in _DOOR_LINE))

    def _plan(self, p) -> None:
        self._leg_start = (float(p[0]), float(p[1]))
        self._path = plan_path(p, self._goal, self._obstacles, self._candidates)
        self._leg = 0
        self._best = self._remaining(*p)

    @staticmethod
    def _door_geom(m: Model, j: int) -> _Door:
        d = m.doors[j]
        wall = shared_wall(m.world.sector(d.sectors[0]), m.world.sector(d.sectors[1]))
        along = (1.0, 0.0) if wall.axis == "h" else (0.0, 1.0)
        return _Door(d.id, (d.cx, d.cy), along, d.radius)

    # ---- per tick ---------------------------------------------------------------

    def _rim(self, ranges: Sequence[float]) -> tuple[float, ...]:
        off = self.radius if self.range_origin == "centre" else 0.0
        return tuple(max(0.0, float(r) - off) for r in ranges)

    def _unexpected(self, x, y, th, rim) -> tuple[float, ...]:
        """The rim ranges the map does not explain (a reading short of the known walls)."""
        cap, radius = self.sensor_range - 1e-6, self.radius
        return tuple(r if (r < cap and r < (t - radius) - _UNEXPECTED) else math.inf
                     for r, t in zip(rim, self._rays.cast(x, y, th)))

    def _closed_door(self, x, y, th, rim, unexpected, prof: Profile) -> str:
        d = self._door
        if not prof.detect_closed or d is None:
            return ""
        if math.hypot(x - d.c[0], y - d.c[1]) > _CLOSED_REACH:
            self._closed_count = 0
            return ""
        seen = False
        for k in (0, 1, 7):
            if not math.isfinite(unexpected[k]):
                continue
            reach = self.radius + rim[k]
            hx = x + reach * math.cos(th + RAY_ANGLES[k]) - d.c[0]
            hy = y + reach * math.sin(th + RAY_ANGLES[k]) - d.c[1]
            along = hx * d.along[0] + hy * d.along[1]
            across = -hx * d.along[1] + hy * d.along[0]
            if abs(across) <= _CLOSED_ON_GAP and abs(along) <= d.r - 0.02:
                seen = True
                break
        self._closed_count = self._closed_count + 1 if seen else 0
        return d.id if self._closed_count >= _CLOSED_TICKS else ""

    def _fail(self, reason: str, door: str) -> Command:
        self._state, self._reason, self._failed_door = FAILED, reason, door
        return Command(0.0, 0.0, FAILED, reason, door)

    def _follow_path(self, x: float, y: float) -> None:
        """Advance past reached waypoints; plan again when far off the leg."""
        while self._leg < len(self._path) - 1:
            wx, wy = self._path[self._leg]
            ax, ay = self._leg_start
            lx, ly = wx - ax, wy - ay
            L2 = lx * lx + ly * ly
            past = L2 > 0 and ((x - ax) * lx + (y - ay) * ly) >= L2
            if math.hypot(x - wx, y - wy) <= _WAYPOINT_REACHED or past:
                self._leg_start = (wx, wy)
                self._leg += 1
            else:
                break
        if not self._escape and self._offset(x, y) > _REPLAN_OFF:
            self._plan((x, y))

    def _offset(self, x: float, y: float) -> float:
        (ax, ay), (bx, by) = self._leg_start, self._path[self._leg]
        lx, ly = bx - ax, by - ay
        L = math.hypot(lx, ly)
        if L < 1e-9:
            return math.hypot(x - ax, y - ay)
        return abs((x - ax) * ly - (y - ay) * lx) / L

    def _remaining(self, x: float, y: float) -> float:
        pts = self._path[self._leg:]
        total = math.hypot(pts[0][0] - x, pts[0][1] - y)
        for (ax, ay), (bx, by) in zip(pts, pts[1:]):
            total += math.hypot(bx - ax, by - ay)
        return total

    def _pursuit(self, x: float, y: float, lookahead: float) -> tuple[float, float]:
        """The point `lookahead` m ahead of the robot's projection on the current leg."""
        (ax, ay), (bx, by) = self._leg_start, self._path[self._leg]
        lx, ly = bx - ax, by - ay
        L = math.hypot(lx, ly)
        if L < 1e-9:
            return (bx, by)
        s = ((x - ax) * lx + (y - ay) * ly) / L
        s = min(max(s, 0.0) + lookahead, L)
        return (ax + lx * s / L, ay + ly * s / L)

    def _near_door(self, x: float, y: float, prof: Profile) -> bool:
        d = self._door
        return d is not None and math.hypot(x - d.c[0], y - d.c[1]) <= prof.door_zone

    def _update_escape(self, t, x, y, th, rim, remaining, prof: Profile) -> None:
        """Wall following engages after `wall_follow_after` s without progress with an
        obstacle ahead, and ends when the robot is 0.3 m nearer the goal than when it
        started and the way to the goal is free, or after 10 s."""
        if not self._escape:
            ahead = min(rim[k] for k in (0, 1, 7))
            if t - self._t_best >= prof.wall_follow_after and ahead < 0.5:
                left = min(rim[1], rim[2])
                right = min(rim[7], rim[6])
                self._escape, self._escape_since = True, t
                self._side = 1 if left <= right else -1
                self._escape_from = math.hypot(self._goal[0] - x, self._goal[1] - y)
            return
        dist = math.hypot(self._goal[0] - x, self._goal[1] - y)
        err = heading_error((x, y, th), self._goal)
        k = int(round(err / (math.pi / 4))) % N_RAYS
        free = rim[k] > 0.8
        if (dist < self._escape_from - 0.3 and free) or t - self._escape_since > 10.0:
            self._escape = False
            self._plan((x, y))
