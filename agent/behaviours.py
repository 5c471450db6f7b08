"""The six behaviours of the controller, the fixed-priority arbiter and the operator profiles.

Skrzypczyk (2004), "The behavior-based controller": six behaviours turn the state and
the range readings into set-points (v, omega); a fixed-priority arbiter picks the
highest-priority behaviour that has an opinion; each operator (FindDoor, TraverseDoor,
GoTo, Wait) is only a set of behaviour priorities and velocity limits (a `Profile`).

Every behaviour is a pure function of a `Situation` (one control tick's view of the
robot) returning a `Vote` or None (no opinion). Ranges in a `Situation` are measured
from the robot's rim; `unexpected` holds the same rays with every reading the map
explains (a known wall where the map puts one) replaced by +inf, so avoidance reacts
only to what the map does not know (furniture, robots, closed doors) and straight drives
planned clear of the known walls stay straight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from shared.core.actions import FD, GT, TD, W

__all__ = [
    "N_RAYS", "RAY_ANGLES", "STOP", "COLLISION_STOP", "WALL_FOLLOW", "AVOID", "DOOR", "GOAL",
    "BEHAVIOURS", "Vote", "Profile", "PROFILES", "Situation", "arbitrate", "wrap",
]

N_RAYS = 8
RAY_ANGLES = tuple(k * 2.0 * math.pi / N_RAYS for k in range(N_RAYS))  # 0 = heading, CCW

STOP = "stop"
COLLISION_STOP = "collision_stop"
WALL_FOLLOW = "wall_follow"
AVOID = "avoid"
DOOR = "door"
GOAL = "goal"
BEHAVIOURS = (STOP, COLLISION_STOP, WALL_FOLLOW, AVOID, DOOR, GOAL)

_FRONT = (0, 1, 7)
_LEFT, _RIGHT = (1, 2), (7, 6)


def wrap(a: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True, slots=True)
class Vote:
    """A behaviour's set-point: linear velocity (m/s), angular velocity (rad/s), who."""

    vel: float
    omega: float
    by: str


@dataclass(frozen=True, slots=True)
class Profile:
    """How one operator drives: its behaviours, highest priority first, and its limits.

    speed and door_speed are fractions of the controller's max_speed (door_speed applies
    within `door_zone` m of the operator's door centre), omega a fraction of max_omega;
    avoid_range and stop_range are rim distances (m) at which avoidance and the
    collision stop engage; wall_follow_after is how long (s) without progress, with an
    obstacle ahead, starts the escape.
    """

    name: str
    priorities: tuple[str, ...]
    speed: float = 1.0
    door_speed: float = 0.8
    omega: float = 1.0
    door_zone: float = 0.9
    avoid_range: float = 0.4
    stop_range: float = 0.06
    wall_follow_after: float = 2.5
    detect_closed: bool = False


PROFILES: dict[str, Profile] = {
    FD: Profile("FindDoor", (STOP, COLLISION_STOP, WALL_FOLLOW, AVOID, DOOR, GOAL),
                detect_closed=True),
    TD: Profile("TraverseDoor", (STOP, COLLISION_STOP, DOOR, AVOID, WALL_FOLLOW, GOAL),
                detect_closed=True),
    GT: Profile("GoTo", (STOP, COLLISION_STOP, WALL_FOLLOW, AVOID, GOAL)),
    W: Profile("Wait", (STOP,), speed=0.0, door_speed=0.0, omega=0.0),
}


@dataclass(frozen=True, slots=True)
class Situation:
    """One control tick as the behaviours see it.

    pose: (x, y, theta); ranges: 8 rim ranges; unexpected: the same with map-explained
    readings as +inf; target: the pursuit point of goal seeking (on the planned leg);
    target_door: the same with the door passage's shorter look-ahead; final: the last
    point of the planned path; near_door: within the profile's door zone; halt: the
    operator is Wait or has ended; escape: wall following is engaged, with `side` +1
    (obstacle on the left) or -1; turning: goal seeking is in its turn-in-place phase.
    """

    pose: tuple[float, float, float]
    ranges: tuple[float, ...]
    unexpected: tuple[float, ...]
    target: tuple[float, float]
    target_door: tuple[float, float]
    final: tuple[float, float]
    near_door: bool
    halt: bool
    escape: bool
    side: int
    turning: bool
    max_speed: float
    max_omega: float
    max_alpha: float


# ---- steering helpers -------------------------------------------------------

_TURN_IN = 0.6  # rad: heading error that starts a turn in place
_TURN_OUT = 0.12  # rad: heading error that ends it
_K_HEADING = 3.0
_SLOW_RADIUS = 0.15  # m: slow down this close to the final point


def heading_error(pose: tuple[float, float, float], point: tuple[float, float]) -> float:
    return wrap(math.atan2(point[1] - pose[1], point[0] - pose[0]) - pose[2])


def turning_phase(turning: bool, err: float) -> bool:
    """The turn-in-place phase with hysteresis: entered above 0.6 rad, left below 0.12."""
    return abs(err) > (_TURN_OUT if turning else _TURN_IN)


def _omega(err: float, lim: float, alpha: float) -> float:
    """P control on heading, bounded so the rotation can brake in time (no overshoot)."""
    mag = min(lim, _K_HEADING * abs(err), math.sqrt(2.0 * alpha * abs(err)))
    return math.copysign(mag, err)


def _seek(s: Situation, point: tuple[float, float], speed: float, by: str) -> Vote:
    err = heading_error(s.pose, point)
    wlim = s.max_omega
    if s.turning:
        return Vote(0.0, _omega(err, wlim, s.max_alpha), by)
    dist = math.hypot(s.final[0] - s.pose[0], s.final[1] - s.pose[1])
    v = speed * max(0.0, math.cos(err))
    v = min(v, max(0.08, speed * dist / _SLOW_RADIUS))
    return Vote(v, _omega(err, wlim, s.max_alpha), by)


# ---- the six behaviours -----------------------------------------------------

def stop(s: Situation, p: Profile) -> Vote | None:
    """Stop: the operator is Wait, or it has finished or failed."""
    return Vote(0.0, 0.0, STOP) if s.halt else None


def collision_stop(s: Situation, p: Profile, below: Vote | None) -> Vote | None:
    """Collision stop: something (known or not) touches the front; no forward motion.

    It wins whenever the front is that close: no forward motion, the rotation of the
    winning lower behaviour is kept (a disc robot may always turn in place), and very
    close it backs off a little.
    """
    front = s.ranges[0]
    diag = min(s.ranges[1], s.ranges[7])
    blocked = front < p.stop_range or diag < 0.6 * p.stop_range
    if not blocked:
        return None
    back = -0.05 * s.max_speed if front < 0.3 * p.stop_range else 0.0
    return Vote(back, below.omega if below is not None else 0.0, COLLISION_STOP)


def wall_follow(s: Situation, p: Profile) -> Vote | None:
    """Wall following, to escape a local minimum: keep whatever is on `side` (known wall or
    not) at 0.25 m from the rim, turning in place away from it when the front closes."""
    if not s.escape:
        return None
    side = s.side
    lat, diag = (2, 1) if side > 0 else (6, 7)
    r = s.ranges
    speed = 0.6 * p.speed * s.max_speed
    if r[0] < 0.3 or r[diag] < 0.22:
        return Vote(0.0, -side * 0.6 * s.max_omega, WALL_FOLLOW)
    d = min(r[lat], r[diag] * math.cos(math.pi / 4))
    if d > 0.8:  # lost it: curve back toward it
        return Vote(0.5 * speed, side * 0.5 * s.max_omega, WALL_FOLLOW)
    w = max(-0.6, min(0.6, 2.5 * (d - 0.25))) * side * s.max_omega
    return Vote(speed, w, WALL_FOLLOW)


_GUARD = 0.2  # m: known walls this near push too while avoiding


def avoid(s: Situation, p: Profile) -> Vote | None:
    """Obstacle avoidance: veer away from unknown obstacles in the direction of travel.

    It engages on unexpected readings only (the planned legs already keep clear of the
    known walls); once engaged, known walls nearer than 0.2 m push as well, and an
    obstacle dead ahead is passed on the freer side (the goal's side when about equal).
    """
    err = heading_error(s.pose, s.target)
    u = s.unexpected
    close = [k for k in range(N_RAYS)
             if u[k] < p.avoid_range and abs(wrap(RAY_ANGLES[k] - err)) <= 3 * math.pi / 8
             and abs(wrap(RAY_ANGLES[k])) <= math.pi / 2]
    if not close:
        return None
    r = s.ranges
    push = 0.0
    for k in (0, 1, 2, 6, 7):
        near = u[k] if u[k] < p.avoid_range else (r[k] if r[k] < _GUARD else math.inf)
        if not math.isfinite(near):
            continue
        reach = p.avoid_range if u[k] < p.avoid_range else _GUARD
        w = (reach - near) / reach
        a = wrap(RAY_ANGLES[k])
        if k == 0:
            left, right = min(r[1], r[2]), min(r[7], r[6])
            if abs(left - right) < 0.2:
                sign = 1.0 if err >= 0 else -1.0
            else:
                sign = 1.0 if left > right else -1.0
            push += sign * w
        else:
            push += -math.copysign(w, a) * math.cos(a) * (1.0 if k in (1, 7) else 0.5)
    diag = math.cos(math.pi / 4)
    front = min(u[0], u[1] / diag, u[7] / diag, r[0] / 0.5 if r[0] < _GUARD else math.inf)
    span = max(p.avoid_range - p.stop_range, 1e-6)
    v = p.speed * s.max_speed * max(0.0, min(1.0, (front - p.stop_range) / span))
    v = max(v, 0.1 * s.max_speed) if front > 2 * p.stop_range else 0.0
    w = max(-1.0, min(1.0, 1.5 * push)) * s.max_omega
    if w == 0.0 and v == 0.0:
        w = 0.5 * s.max_omega
    return Vote(v, w, AVOID)


def door(s: Situation, p: Profile) -> Vote | None:
    """Door alignment and passage: near the door, track the planned leg tightly and slowly."""
    if not s.near_door:
        return None
    return _seek(s, s.target_door, p.door_speed * s.max_speed, DOOR)


def goal(s: Situation, p: Profile) -> Vote | None:
    """Goal seeking: pursue the planned straight leg toward the operator's end point."""
    return _seek(s, s.target, p.speed * s.max_speed, GOAL)


_SIMPLE: dict[str, Callable[[Situation, Profile], Vote | None]] = {
    STOP: stop, WALL_FOLLOW: wall_follow, AVOID: avoid, DOOR: door, GOAL: goal,
}


def arbitrate(s: Situation, p: Profile, only: Sequence[str] | None = None) -> Vote:
    """The fixed-priority arbiter: the first behaviour of p.priorities with an opinion wins.

    Collision stop is a veto on forward motion: it wins over every behaviour below it
    whose vote would drive forward into the obstacle, keeping that vote's rotation.
    `only` restricts the enabled behaviours (tests). With no opinion at all: stop.
    """
    order = [b for b in p.priorities if only is None or b in only]
    for i, name in enumerate(order):
        if name == COLLISION_STOP:
            below = _first(s, p, order[i + 1:])
            veto = collision_stop(s, p, below)
            return veto if veto is not None else (below or Vote(0.0, 0.0, STOP))
        v = _SIMPLE[name](s, p)
        if v is not None:
            return v
    return Vote(0.0, 0.0, STOP)


def _first(s: Situation, p: Profile, names: Sequence[str]) -> Vote | None:
    for name in names:
        v = _SIMPLE[name](s, p)
        if v is not None:
            return v
    return None
