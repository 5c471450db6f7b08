"""Where robots at rest stand (beyond the paper): clear of doors, portals and each other.

The paper's Wait leaves a robot wherever its last action ended, and a GoTo ends on the
first tick inside its target sector, i.e. in the opening. Robots at rest there block
everyone behind them. `park_spots` gives every robot whose action this stage is Wait a
spot in its sector that keeps DOOR_CLEAR from every door disc, PORTAL_CLEAR from every
open shared wall and ROBOT_CLEAR from every other robot, near the sector's walls (out of
the traffic), nearest to where it stands; None when it stands clear already (or is in a
door disc, which it may only leave by a planned action, unless the door is believed
closed: the model has no way out of it then, and the robot, which came in from one side
and never passed the door, backs out to that side's exit point). Pure and deterministic: every
replica computes the same spots from the same stage input and joint action, so robots
never pick one spot twice (lower ids choose first).
"""

from __future__ import annotations

import math

from shared.core.actions import Action
from shared.core.contention import exit_point
from shared.core.model import Model
from shared.core.stage import StageInput
from shared.core.world import Point

__all__ = ["park_spots", "DOOR_CLEAR", "PORTAL_CLEAR", "ROBOT_CLEAR"]

DOOR_CLEAR = 0.3  # m kept between a parked robot's rim and a door disc
PORTAL_CLEAR = 0.5  # m kept between a parked robot's rim and an open shared wall
ROBOT_CLEAR = 0.2  # m kept between the rims of a parked robot and any other
_SIDE = 0.08  # m kept between a parked robot's rim and its sector's sides
_STEP = 0.1  # m, the candidate lattice
_WALL_WEIGHT = 1.0  # m of drive a spot 1 m further from the walls costs
_TILE = 8  # lattice points per side of a tile of the spot search
_BOUND = 1e-5  # m taken off a tile's cost bound: far above the costs' rounding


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
    closed = {d for d, p in stage.beliefs if p == 0}
    for m in waiting:
        v = model.index[m.vertex]
        others = taken + [o.position for o in waiting if o.robot != m.robot]
        if model.is_door(v) and model.door_of(v).id in closed:
            out[m.robot] = spot = _back_out(model, v, m.position, others)
            taken.append(spot if spot is not None else m.position)
        elif model.is_door(v) or _clear(model, v, m.position, r, others):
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


def _back_out(model: Model, v: int, p: Point, others) -> Point | None:
    """The exit point of door v on the side of p (None when others leave none): into the
    sector whose rim point of the door is the nearer (on the wall line, the first)."""
    sides = [model.index[sid] for sid in model.door_of(v).sectors]
    sv = min(sides, key=lambda s: math.dist(p, model.exit_point(v, s)))
    pt = exit_point(model, v, sv, others)
    return None if pt is None else Point(*pt)


def _inside(sec, x: float, y: float, r: float) -> bool:
    """The sector's own keep-out: _SIDE from its sides."""
    return min(x - sec.xmin, sec.xmax - x, y - sec.ymin, sec.ymax - y) - r - _SIDE >= 0.0


_DOOR, _ALONG_X, _ALONG_Y, _ROBOT = 0, 1, 2, 3


def _keepouts(model: Model, v: int, others) -> list[tuple]:
    """Sector v's doors, open portals and the `others` as checks for `_keeps_out`."""
    out: list[tuple] = [(_DOOR, d.cx, d.cy, d.radius) for d in model.doors_at[v]]
    out += [(_ALONG_X if w.axis == "h" else _ALONG_Y, w.lo, w.hi, w.at)
            for w in model.portals[v]]
    out += [(_ROBOT, o[0], o[1], 0.0) for o in others]
    return out


def _keeps_out(checks: list[tuple], x: float, y: float, r: float) -> bool:
    """Whether (x, y) keeps DOOR_CLEAR from the door discs, PORTAL_CLEAR from the
    portals and ROBOT_CLEAR from the robots of `checks` (the clearances of the numpy grid
    this replaced, in the same floats: abs(complex) is libm's hypot, as np.hypot, where
    math.hypot rounds otherwise). A check that fails moves to the front."""
    for k, (kind, a, b, c) in enumerate(checks):
        if kind == _DOOR:
            out = abs(complex(x - a, y - b)) - c - r - DOOR_CLEAR >= 0.0
        elif kind == _ROBOT:
            out = abs(complex(x - a, y - b)) - 2 * r - ROBOT_CLEAR >= 0.0
        else:
            along, across = (x, y) if kind == _ALONG_X else (y, x)
            out = abs(complex(min(max(along, a), b) - along, across - c)) - r - PORTAL_CLEAR >= 0.0
        if not out:
            if k:
                checks.insert(0, checks.pop(k))
            return False
    return True


def _clear(model: Model, v: int, p: Point, r: float, others) -> bool:
    x, y = float(p[0]), float(p[1])
    return _inside(model.sectors[v], x, y, r) and _keeps_out(_keepouts(model, v, others), x, y, r)


def _choose(model: Model, v: int, p: Point, r: float, others) -> Point | None:
    """The clear lattice point of least (cost in micrometres, x, y), the order of the
    numpy grid this replaced.

    Only points inside the sector's own keep-out count: min(x - xmin, xmax - x, y - ymin,
    ymax - y) - r - _SIDE >= 0 holds exactly when it holds for the x and the y terms apart
    (rounding is monotonic), so they are a product of x and y ranges. They are taken in
    tiles of _TILE x _TILE points, nearest tile first by a lower bound of its costs; the
    clear points of the tiles taken so far are ordered, and the least is the answer once
    no later tile can hold a lower one."""
    sec = model.sectors[v]
    xs = [k * _STEP for k in range(math.ceil(sec.xmin / _STEP), math.floor(sec.xmax / _STEP) + 1)]
    ys = [k * _STEP for k in range(math.ceil(sec.ymin / _STEP), math.floor(sec.ymax / _STEP) + 1)]
    sx = [min(x - sec.xmin, sec.xmax - x) for x in xs]
    sy = [min(y - sec.ymin, sec.ymax - y) for y in ys]
    ix = [i for i, s in enumerate(sx) if s - r - _SIDE >= 0.0]
    iy = [j for j, s in enumerate(sy) if s - r - _SIDE >= 0.0]
    px, py = float(p[0]), float(p[1])
    nx, ny = len(xs), len(ys)
    tiles = []
    for a in range(0, len(ix), _TILE):
        cols = ix[a:a + _TILE]
        gx = max(0.0, xs[cols[0]] - px, px - xs[cols[-1]])
        sxm = min(sx[i] for i in cols)
        for b in range(0, len(iy), _TILE):
            rows = iy[b:b + _TILE]
            gy = max(0.0, ys[rows[0]] - py, py - ys[rows[-1]])
            low = math.sqrt(gx * gx + gy * gy) + _WALL_WEIGHT * min(sxm, min(sy[j] for j in rows))
            tiles.append((low, a, b, cols, rows))
    tiles.sort()
    checks = _keepouts(model, v, others)
    best: list[int] = []  # clear points: (cost in micrometres, x index, y index) as one int
    for t, (_, _, _, cols, rows) in enumerate(tiles):
        for j in rows:
            y, syj = ys[j], sy[j]
            for i in cols:
                if _keeps_out(checks, xs[i], y, r):
                    side = sx[i] if sx[i] < syj else syj
                    c = round((abs(complex(xs[i] - px, y - py)) + _WALL_WEIGHT * side) * 1e6)
                    best.append((c * nx + i) * ny + j)
        # every later tile's costs are >= its bound: its keys are above `below`
        below = (math.floor((tiles[t + 1][0] - _BOUND) * 1e6) * nx * ny if t + 1 < len(tiles)
                 else math.inf)
        if best and min(best) < below:
            i, j = divmod(min(best) % (nx * ny), ny)
            return Point(xs[i], ys[j])
    return None
