"""The stage game's options as they were built before the one-pass rewrite (one action
at a time through Model.result and the reconstruction's end-point formulas): the
reference tests/unit/test_game_reference.py compares StageGame with, bit for bit."""

from __future__ import annotations

import math

from shared.core.actions import FD, TD, WAIT
from shared.core.model import INF
from shared.core.quant import q
from shared.core.world import Point


def end_point(m, v: int, a, p) -> Point:
    """FindDoor on the rim towards the robot (where it is, inside the disc), TraverseDoor
    at the exit point, GoTo at the portal point, Wait where it is."""
    if a.is_wait:
        return Point(p[0], p[1])
    if a.op == FD:
        d = m.door_of(a.target)
        dx, dy = p[0] - d.cx, p[1] - d.cy
        L = math.hypot(dx, dy)
        if L <= d.radius:
            return Point(p[0], p[1])
        return Point(d.cx + d.radius * dx / L, d.cy + d.radius * dy / L)
    if a.op == TD:
        return m.exit_point(v, a.target)
    return m._walls[(v, a.target)].nearest(p, m.world.params.portal_clearance)


def energy(m, v: int, a, p, mode: str = "physical") -> int:
    if a.is_wait:
        return 0
    e = m.edges[(v, a.target)]
    if mode == "graph":
        return e.weight
    end = end_point(m, v, a, p)
    return q(math.hypot(end[0] - p[0], end[1] - p[1]) * e.factor)


def options(m, vertices, positions, unexplored, mode="physical", free_moves="useful",
            banned=()) -> tuple:
    """Per robot, its (action, energy, dist, claim) rows in canonical order."""
    results = sorted({m.result(v, a) for v in vertices for a in m.actions(v)})
    dmin = dict(zip(results, m.dmin(unexplored, results)))
    bans = tuple(banned) or (-1,) * len(vertices)
    out = []
    for v, p, ban in zip(vertices, positions, bans):
        opts = []
        for a in m.actions(v):
            if not a.is_wait and a.target == ban:
                continue
            x1 = m.result(v, a)
            d = dmin[x1]
            if d == INF:
                continue
            e = energy(m, v, a, p, mode)
            claim = x1 if x1 in unexplored else -1
            if (not a.is_wait and e == 0 and free_moves == "useful" and claim < 0
                    and not d < dmin[v]):
                continue
            opts.append((a, e, d, claim))
        if not opts:
            opts.append((WAIT, 0, 0, -1))
        out.append(tuple(opts))
    return tuple(out)
