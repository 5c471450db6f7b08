"""Physics of one world: walls, doors, furniture and disc robots in a pymunk space.

A pure library (no Zenoh, no clock, no threads). The space is single-threaded and
stepped with a fixed dt, bodies and shapes are added in a fixed order and every
random draw comes from a numpy Generator seeded by `seed`, so the same calls give
the same trajectories bit for bit.

Geometry built from the world:
- a zero-thickness wall on every sector boundary, except on links (corridor parts
  joined sector to sector are open) and except a gap of width 2r at every door;
- the workspace's outer rectangle;
- a closed door is a blocking segment across its gap;
- static furniture boxes in each sector, more and larger with its clutter
  coefficient, placed against the sector's walls and kept `robot_diameter + 0.1` m
  away from every straight drive the planner may order in that sector (between the
  centre, the door exit points, the door centres, the link portals and the robots'
  starts) and out of every door's approach disc (radius r + robot_diameter + 0.1).

Door states: door j (file order) is open iff u_j < o_j, with
u = numpy.random.default_rng(seed).random(n_doors); under seed 0 the paper's D3,6
(o = 0.2, u = 0.813) is closed. Furniture uses default_rng([seed, 1]), range noise
default_rng([seed, 2]).

Robots are discs of the world's robot diameter driven like a differential drive:
a kinematic control body carries the commanded (v, omega) along the robot's
heading and a pivot and gear joint with bounded force pull the robot after it
(pymunk's "tank" pattern), so robots slide along walls and stop at obstacles; a
robot at zero set-point has its brakes on (5x the drive force) and holds its place
against another robot's push. Commands are clamped to
`Limits` and ramped with their acceleration limits every physics step.

Range sensors: 8 per robot, index k looks at heading + k*pi/4 (index 0 straight
ahead, counter-clockwise). A range is measured from the robot's **rim** (so 0 is
touching) to the first wall, door, box or other robot, capped at `sensor_range`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pymunk

from shared.core.world import Door, Sector, World, shared_wall, wall_segments

__all__ = ["Limits", "Box", "PhysicsWorld", "N_SENSORS", "SENSOR_ANGLES", "draw_doors"]

N_SENSORS = 8
SENSOR_ANGLES = tuple(k * 2.0 * math.pi / N_SENSORS for k in range(N_SENSORS))
_MARGIN = 0.1  # metres of extra clearance around drives and door approaches
_ROBOT_MASS = 10.0  # kg
_DRIVE_FORCE = 400.0  # N, the pivot joint's bound
_DRIVE_TORQUE = 100.0  # N m, the gear joint's bound
_HOLD = 5.0  # a stopped robot's joints hold this many times the drive force (brakes on)

try:  # the raw Chipmunk call is about twice as fast as Space.segment_query_first
    from pymunk._chipmunk_cffi import ffi as _ffi, lib as _lib
except ImportError:  # pragma: no cover - a pymunk without the cffi module
    _ffi = _lib = None


class Limits(NamedTuple):
    """Drive limits of every robot."""

    max_vel: float = 0.6  # m/s, forward and backward
    max_omega: float = 2.0  # rad/s
    max_acc: float = 1.0  # m/s^2
    max_alpha: float = 4.0  # rad/s^2


class Box(NamedTuple):
    """A furniture box: an axis-aligned rectangle in sector `sector`."""

    sector: str
    xmin: float
    ymin: float
    xmax: float
    ymax: float


@dataclass(slots=True)
class _Robot:
    rid: int
    body: pymunk.Body
    shape: pymunk.Circle
    control: pymunk.Body
    filter: pymunk.ShapeFilter
    target: tuple[float, float] = (0.0, 0.0)
    v: float = 0.0
    w: float = 0.0
    joints: tuple = field(default_factory=tuple)
    holding: bool = False


def draw_doors(world: World, seed: int = 0) -> dict[str, bool]:
    """The doors' true states drawn from their open probabilities with `seed`."""
    u = np.random.default_rng(seed).random(len(world.doors))
    return {d.id: bool(u[j] < d.open_probability) for j, d in enumerate(world.doors)}


class PhysicsWorld:
    """A pymunk simulation of one world with disc robots and 8 range sensors each."""

    def __init__(self, world: World, seed: int = 0, doors: dict[str, bool] | None = None,
                 dt: float = 0.01, sensor_range: float = 4.0, noise: float = 0.0,
                 limits: Limits = Limits()):
        if dt <= 0:
            raise ValueError("dt must be positive")
        self.world = world
        self.seed = seed
        self.dt = dt
        self.sensor_range = sensor_range
        self.noise = noise
        self.limits = limits
        self.radius = world.params.robot_diameter / 2.0
        self.time = 0.0
        self.steps = 0
        self._noise_rng = np.random.default_rng([seed, 2])
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = 10
        self.space.collision_slop = 0.001
        self._robots: dict[int, _Robot] = {}
        self._order: list[_Robot] = []
        self.walls: list[tuple[tuple[float, float], tuple[float, float]]] = wall_segments(self.world)
        for a, b in self.walls:
            self._add_static(pymunk.Segment(self.space.static_body, a, b, 0.0))
        self.boxes: list[Box] = self._furnish()
        for bx in self.boxes:
            self._add_static(pymunk.Poly(self.space.static_body, [
                (bx.xmin, bx.ymin), (bx.xmax, bx.ymin), (bx.xmax, bx.ymax), (bx.xmin, bx.ymax)],
                radius=0.0))
        self._door_shapes: dict[str, pymunk.Segment] = {}
        self._door_open: dict[str, bool] = {}
        state = draw_doors(world, seed)
        for did, is_open in (doors or {}).items():
            world.door(did)  # KeyError for an unknown door
            state[did] = bool(is_open)
        for d in world.doors:
            a, b = self._door_gap(d)
            self._door_shapes[d.id] = pymunk.Segment(self.space.static_body, a, b, 0.0)
            self._door_shapes[d.id].friction = 0.0
            self._door_open[d.id] = True
            self.set_door(d.id, state[d.id])
        self._info = _ffi.new("cpSegmentQueryInfo *") if _ffi is not None else None

    # ---- construction -------------------------------------------------------

    def _add_static(self, shape: pymunk.Shape) -> None:
        shape.friction = 0.0
        shape.elasticity = 0.0
        self.space.add(shape)

    def _door_gap(self, d: Door) -> tuple[tuple[float, float], tuple[float, float]]:
        wall = shared_wall(self.world.sector(d.sectors[0]), self.world.sector(d.sectors[1]))
        if wall.axis == "h":
            return (d.cx - d.radius, d.cy), (d.cx + d.radius, d.cy)
        return (d.cx, d.cy - d.radius), (d.cx, d.cy + d.radius)

    def _exit_point(self, d: Door, s: Sector) -> tuple[float, float]:
        wall = shared_wall(self.world.sector(d.sectors[0]), self.world.sector(d.sectors[1]))
        if wall.axis == "h":
            return d.cx, d.cy + (d.radius if s.centre.y > wall.at else -d.radius)
        return d.cx + (d.radius if s.centre.x > wall.at else -d.radius), d.cy

    def _keep_clear(self, s: Sector) -> tuple[list, list]:
        """Segments that must stay passable in s, and discs that must stay empty."""
        w = self.world
        pts = [tuple(s.centre)]
        doors = [d for d in w.doors if s.id in d.sectors]
        pts += [self._exit_point(d, s) for d in doors]
        strips = []
        for a, b in w.links:
            if s.id in (a, b):
                wall = shared_wall(s, w.sector(b if a == s.id else a))
                pts.append(tuple(wall.nearest(s.centre, w.params.portal_clearance)))
                # the whole portal is an open boundary: keep a strip along it clear
                strips.append(((wall.lo, wall.at), (wall.hi, wall.at)) if wall.axis == "h"
                              else ((wall.at, wall.lo), (wall.at, wall.hi)))
        pts += [tuple(r.position) for r in w.robots if r.sector == s.id]
        segs = list(strips)
        for i, p in enumerate(pts):
            for q in pts[i + 1:]:
                segs.append((p, q))
            for d in doors:
                segs.append((p, (d.cx, d.cy)))
        discs = [((d.cx, d.cy), d.radius + w.params.robot_diameter + _MARGIN) for d in doors]
        discs += [(p, w.params.robot_diameter + _MARGIN) for p in pts]
        return segs, discs

    def _furnish(self) -> list[Box]:
        rng = np.random.default_rng([self.seed, 1])
        clear = self.world.params.robot_diameter + _MARGIN
        boxes: list[Box] = []
        for s in self.world.sectors:
            c = s.clutter
            if c <= 0:
                continue
            segs, discs = self._keep_clear(s)
            n = int(round(c * s.area / 2.0)) + 1
            placed: list[Box] = []
            for _ in range(n):
                for _attempt in range(40):
                    length = rng.uniform(0.3, 0.4 + 1.0 * min(c, 1.0))
                    depth = rng.uniform(0.3, 0.35 + 0.4 * min(c, 1.0))
                    side = int(rng.integers(4))
                    u = rng.random()
                    bx = _against(s, side, length, depth, u)
                    if bx is None:
                        continue
                    if any(_seg_rect_dist(p, q, bx) < clear for p, q in segs):
                        continue
                    if any(_point_rect_dist(p, bx) < r for p, r in discs):
                        continue
                    if any(_rects_overlap(bx, o[1:], 0.05) for o in placed):
                        continue
                    placed.append(Box(s.id, *bx))
                    break
            boxes += placed
        return boxes

    # ---- robots -------------------------------------------------------------

    def add_robot(self, rid: int, x: float, y: float, theta: float = 0.0) -> None:
        """Put robot rid's disc at (x, y) facing theta (rad); ValueError if rid exists."""
        if rid in self._robots:
            raise ValueError(f"robot {rid} already exists")
        body = pymunk.Body(_ROBOT_MASS, pymunk.moment_for_circle(_ROBOT_MASS, 0.0, self.radius))
        body.position = (x, y)
        body.angle = theta
        shape = pymunk.Circle(body, self.radius)
        shape.friction = 0.0
        shape.elasticity = 0.0
        group = len(self._order) + 1
        shape.filter = pymunk.ShapeFilter(group=group)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = (x, y)
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        pivot.max_force = _DRIVE_FORCE
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = 0.0
        gear.max_force = _DRIVE_TORQUE
        self.space.add(body, shape, control, pivot, gear)
        r = _Robot(rid, body, shape, control, shape.filter, joints=(pivot, gear))
        self._robots[rid] = r
        self._order.append(r)

    def is_free(self, x: float, y: float, clearance: float = 0.02) -> bool:
        """Whether a robot disc at (x, y) touches no wall, door, box or robot."""
        return self.space.point_query_nearest((x, y), self.radius + clearance,
                                              pymunk.ShapeFilter()) is None

    def free_spot(self, x: float, y: float, sector: Sector | None = None) -> tuple[float, float]:
        """The free robot position nearest (x, y) on a spiral (inside `sector` if given)."""
        r = self.radius
        for ring in range(0, 60):
            rad = ring * 0.1
            k = max(1, int(2 * math.pi * rad / 0.1))
            for i in range(k):
                a = 2 * math.pi * i / k
                px, py = x + rad * math.cos(a), y + rad * math.sin(a)
                if sector is not None and not (sector.xmin + r <= px <= sector.xmax - r
                                               and sector.ymin + r <= py <= sector.ymax - r):
                    continue
                if not (r <= px <= self.world.width - r and r <= py <= self.world.height - r):
                    continue
                if self.is_free(px, py):
                    return px, py
        raise ValueError(f"no free spot near ({x:g}, {y:g})")

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return tuple(r.rid for r in self._order)

    def command(self, rid: int, vel: float, omega: float) -> None:
        """Set robot rid's velocity set-point, clamped to the limits (ramped in `step`)."""
        lim = self.limits
        if not (math.isfinite(vel) and math.isfinite(omega)):
            vel, omega = 0.0, 0.0
        self._robots[rid].target = (min(max(vel, -lim.max_vel), lim.max_vel),
                                    min(max(omega, -lim.max_omega), lim.max_omega))

    def step(self) -> None:
        """Advance the simulation by one dt."""
        dv = self.limits.max_acc * self.dt
        dw = self.limits.max_alpha * self.dt
        for r in self._order:
            tv, tw = r.target
            v, w = r.v, r.w
            if v != tv:
                v = tv if abs(tv - v) <= dv else v + math.copysign(dv, tv - v)
                r.v = v
            if w != tw:
                w = tw if abs(tw - w) <= dw else w + math.copysign(dw, tw - w)
                r.w = w
            hold = v == 0.0 and w == 0.0
            if hold != r.holding:
                r.holding = hold
                k = _HOLD if hold else 1.0
                r.joints[0].max_force = k * _DRIVE_FORCE
                r.joints[1].max_force = k * _DRIVE_TORQUE
            a = r.body.angle
            r.control.velocity = (v * math.cos(a), v * math.sin(a))
            r.control.angular_velocity = w
        self.space.step(self.dt)
        self.steps += 1
        self.time = self.steps * self.dt

    def pose(self, rid: int) -> tuple[float, float, float]:
        """(x, y, theta) of robot rid, theta wrapped to (-pi, pi]."""
        b = self._robots[rid].body
        p = b.position
        return p.x, p.y, _wrap(b.angle)

    def touching(self, rid: int) -> frozenset[str]:
        """What robot rid's disc is in contact with now: any of "wall" (walls and closed
        doors), "furniture", "robot"."""
        out: set[str] = set()
        body = self._robots[rid].body

        def note(arb) -> None:
            for sh in arb.shapes:
                if sh.body is body:
                    continue
                if sh.body.body_type == pymunk.Body.DYNAMIC:
                    out.add("robot")
                elif isinstance(sh, pymunk.Poly):
                    out.add("furniture")
                else:
                    out.add("wall")

        body.each_arbiter(note)
        return frozenset(out)

    def velocity(self, rid: int) -> tuple[float, float]:
        """(v along the heading, omega) robot rid really moves with."""
        b = self._robots[rid].body
        a = b.angle
        vx, vy = b.velocity
        return vx * math.cos(a) + vy * math.sin(a), b.angular_velocity

    def commanded(self, rid: int) -> tuple[float, float]:
        """The ramped (v, omega) set-point robot rid drives with now."""
        r = self._robots[rid]
        return r.v, r.w

    def ranges(self, rid: int) -> tuple[float, ...]:
        """8 ranges from the rim (m), index 0 = heading, counter-clockwise; capped."""
        r = self._robots[rid]
        b = r.body
        x, y = b.position
        th = b.angle
        reach = self.radius + self.sensor_range
        out = []
        if _lib is not None:
            sp = self.space._space
            info = self._info
            null = _ffi.NULL
            f = r.filter
            for k in range(N_SENSORS):
                a = th + SENSOR_ANGLES[k]
                end = (x + reach * math.cos(a), y + reach * math.sin(a))
                if _lib.cpSpaceSegmentQueryFirst(sp, (x, y), end, 0.0, f, info) != null:
                    out.append(info.alpha * reach - self.radius)
                else:
                    out.append(self.sensor_range)
        else:  # pragma: no cover
            for k in range(N_SENSORS):
                a = th + SENSOR_ANGLES[k]
                end = (x + reach * math.cos(a), y + reach * math.sin(a))
                hit = self.space.segment_query_first((x, y), end, 0.0, r.filter)
                out.append(self.sensor_range if hit is None else hit.alpha * reach - self.radius)
        if self.noise > 0:
            eps = self._noise_rng.normal(0.0, self.noise, N_SENSORS)
            out = [v + float(e) for v, e in zip(out, eps)]
        return tuple(min(max(v, 0.0), self.sensor_range) for v in out)

    # ---- doors --------------------------------------------------------------

    def set_door(self, door_id: str, open: bool) -> bool:
        """Open or close a door; return whether its state changed (KeyError if unknown)."""
        shape = self._door_shapes[door_id]
        open = bool(open)
        if self._door_open[door_id] == open:
            return False
        if open:
            self.space.remove(shape)
        else:
            self.space.add(shape)
        self._door_open[door_id] = open
        return True

    def door_open(self, door_id: str) -> bool:
        return self._door_open[door_id]

    @property
    def doors(self) -> dict[str, bool]:
        """Every door's state, in file order."""
        return dict(self._door_open)


# ---- geometry helpers -------------------------------------------------------

def _wrap(a: float) -> float:
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def _against(s: Sector, side: int, length: float, depth: float, u: float):
    """A box of length x depth flush against side (0 S, 1 N, 2 W, 3 E) of s, or None."""
    if side in (0, 1):
        span = s.xmax - s.xmin
        if length > span or depth > (s.ymax - s.ymin) / 2:
            return None
        x0 = s.xmin + u * (span - length)
        y0 = s.ymin if side == 0 else s.ymax - depth
        return (x0, y0, x0 + length, y0 + depth)
    span = s.ymax - s.ymin
    if length > span or depth > (s.xmax - s.xmin) / 2:
        return None
    y0 = s.ymin + u * (span - length)
    x0 = s.xmin if side == 2 else s.xmax - depth
    return (x0, y0, x0 + depth, y0 + length)


def _point_rect_dist(p, r) -> float:
    dx = max(r[0] - p[0], 0.0, p[0] - r[2])
    dy = max(r[1] - p[1], 0.0, p[1] - r[3])
    return math.hypot(dx, dy)


def _point_seg_dist(p, a, b) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else min(max(((p[0] - ax) * dx + (p[1] - ay) * dy) / L2, 0.0), 1.0)
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def _seg_hits_rect(a, b, r) -> bool:
    """Liang-Barsky: whether segment ab meets rectangle r."""
    t0, t1 = 0.0, 1.0
    dx, dy = b[0] - a[0], b[1] - a[1]
    for p, q in ((-dx, a[0] - r[0]), (dx, r[2] - a[0]), (-dy, a[1] - r[1]), (dy, r[3] - a[1])):
        if p == 0:
            if q < 0:
                return False
        else:
            t = q / p
            if p < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True


def _seg_rect_dist(a, b, r) -> float:
    if _seg_hits_rect(a, b, r):
        return 0.0
    corners = ((r[0], r[1]), (r[2], r[1]), (r[2], r[3]), (r[0], r[3]))
    return min(_point_rect_dist(a, r), _point_rect_dist(b, r),
               *(_point_seg_dist(c, a, b) for c in corners))


def _rects_overlap(a, b, gap: float) -> bool:
    return not (a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1])
