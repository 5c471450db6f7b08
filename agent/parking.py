"""Where robots at rest stand (beyond the paper): clear of doors, portals and each other.

The paper's Wait leaves a robot wherever its last action ended, and a GoTo ends on the
first tick inside its target sector, i.e. in the opening. Robots at rest there block
everyone behind them. `park_spots` gives every robot whose action this stage is Wait a
spot in its sector that keeps DOOR_CLEAR from every door disc, PORTAL_CLEAR from every
open shared wall and ROBOT_CLEAR from every other robot, near the sector's walls (out of
the traffic), nearest to where it stands; None when it stands clear already (or is in a
door disc, which it may only leave by a planned action). Pure and deterministic: every
replica computes the same spots from the same stage input and joint action, so robots
never pick one spot twice (lower ids choose first).
"""

from __future__ import annotations

import math

import numpy as np

from shared.core.actions import Action
from shared.core.model import Model
from shared.core.stage import StageInput
from shared.core.world import Point, shared_wall

__all__ = ["park_spots", "DOOR_CLEAR", "PORTAL_CLEAR", "ROBOT_CLEAR"]

DOOR_CLEAR = 0.3  # m kept between a parked robot's rim and a door disc
PORTAL_CLEAR = 0.5  # m kept between a parked robot's rim and an open shared wall
ROBOT_CLEAR = 0.2  # m kept between the rims of a parked robot and any other
_SIDE = 0.08  # m kept between a parked robot's rim and its sector's sides
_STEP = 0.1  # m, the candidate lattice
_WALL_WEIGHT = 1.0  # m of drive a spot 1 m further from the walls costs


def park_spots(model: Model, stage: StageInput, actions: tuple[Action, ...],
               only: int | None = None) -> dict[int, Point | None]:
    """robot -> its parking spot (None: stay) for every member whose action is Wait.

    With `only` (a robot id), stop once that robot's spot is known: the spots of higher
    ids that must move are left out (they never change a lower id's spot)."""
    r = model.world.params.robot_diameter / 2.0
    taken = [b.position for b in stage.bodies]
    taken += [m.position for m, a in zip(stage.members, actions) if not a.is_wait]
    waiting = [m for m, a in zip(stage.members, actions) if a.is_wait]
    out: dict[int, Point | None] = {}
    movers = []
    for m in waiting:
        v = model.index[m.vertex]
        others = taken + [o.position for o in waiting if o.robot != m.robot]
        if model.is_door(v) or _clear(model, v, m.position, r, others):
            out[m.robot] = None
            taken.append(m.position)
        else:
            movers.append((m, v))
    for m, v in movers:  # in id order: a lower id's spot is taken for the higher ones
        if only is not None and only in out:
            break
        spot = _choose(model, v, m.position, r, taken)
        out[m.robot] = spot
        taken.append(spot if spot is not None else m.position)
    return out


def _portals(model: Model, v: int):
    sec = model.sectors[v]
    return [shared_wall(sec, model.sectors[j]) for j in model.succ[v] if not model.is_door(j)]


def _doors(model: Model, v: int):
    sid = model.sectors[v].id
    return [d for d in model.doors if sid in d.sectors]


def _clearance(model: Model, v: int, pts: np.ndarray, r: float, others) -> np.ndarray:
    """Per point: how far it is inside every keep-out (>= 0 everywhere means clear)."""
    sec = model.sectors[v]
    x, y = pts[:, 0], pts[:, 1]
    m = np.minimum.reduce([x - sec.xmin, sec.xmax - x, y - sec.ymin, sec.ymax - y]) - r - _SIDE
    for d in _doors(model, v):
        m = np.minimum(m, np.hypot(x - d.cx, y - d.cy) - d.radius - r - DOOR_CLEAR)
    for w in _portals(model, v):
        along, across = (x, y) if w.axis == "h" else (y, x)
        gap = np.hypot(np.clip(along, w.lo, w.hi) - along, across - w.at)
        m = np.minimum(m, gap - r - PORTAL_CLEAR)
    for o in others:
        m = np.minimum(m, np.hypot(x - o[0], y - o[1]) - 2 * r - ROBOT_CLEAR)
    return m


def _clear(model: Model, v: int, p: Point, r: float, others) -> bool:
    return bool(_clearance(model, v, np.array([[p[0], p[1]]]), r, others)[0] >= 0.0)


def _choose(model: Model, v: int, p: Point, r: float, others) -> Point | None:
    sec = model.sectors[v]
    xs = np.arange(math.ceil(sec.xmin / _STEP), math.floor(sec.xmax / _STEP) + 1) * _STEP
    ys = np.arange(math.ceil(sec.ymin / _STEP), math.floor(sec.ymax / _STEP) + 1) * _STEP
    if not xs.size or not ys.size:
        return None
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    pts = pts[_clearance(model, v, pts, r, others) >= 0.0]
    if not pts.shape[0]:
        return None
    x, y = pts[:, 0], pts[:, 1]
    side = np.minimum.reduce([x - sec.xmin, sec.xmax - x, y - sec.ymin, sec.ymax - y])
    cost = np.hypot(x - p[0], y - p[1]) + _WALL_WEIGHT * side
    # lexicographic on (cost in micrometres, x, y): the same spot on every machine
    key = np.lexsort((y, x, np.round(cost * 1e6)))
    best = pts[key[0]]
    return Point(float(best[0]), float(best[1]))
