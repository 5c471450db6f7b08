"""The topological model M = (V, W) of a world: eq. (2) weights, path tables, operators.

Vertices are indices 0..V-1: sectors in file order, then doors in file order. Weights
are quantised (`shared.core.quant.q`) so every path cost is an exact integer. A `Model` is
built for one world and one set of door beliefs; the all-pairs min-cost table is
computed once when the model is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from shared.core.actions import FD, GT, TD, WAIT, Action
from shared.core.quant import q
from shared.core.world import Point, World, shared_wall

__all__ = ["Model", "ENERGY_MODES", "INF", "TRIES"]

ENERGY_MODES = ("physical", "graph")
INF = -1  # marks "no path" in integer path tables
_FAR = np.int64(1 << 61)  # "no path yet" in Floyd-Warshall: two of them still fit int64
TRIES = 3  # an edge on which this many actions timed out is left out of the graph


@dataclass(frozen=True, slots=True)
class _Edge:
    factor: float  # the eq. (2) factor multiplying L
    weight: int  # quantised centre-to-centre weight w_ij


class Model:
    """Eq. (2) digraph, min-cost paths, admissible actions, end points and energies."""

    def __init__(self, world: World, beliefs: dict[str, float] | None = None,
                 hysteresis: float = 0.1, failures: dict[tuple[str, str], int] | None = None):
        """`failures` (beyond the paper): per edge (from id, to id), how often an action
        on it timed out; its eq. (2) factor is multiplied by 1 + failures, and from TRIES
        on the edge is left out."""
        self.world = world
        self.sectors = world.sectors
        self.doors = world.doors
        self.n_sectors = len(world.sectors)
        self.n = len(world.sectors) + len(world.doors)
        self.ids: tuple[str, ...] = tuple(s.id for s in world.sectors) + tuple(d.id for d in world.doors)
        self.index = {vid: i for i, vid in enumerate(self.ids)}
        self.names: tuple[str, ...] = tuple(s.name for s in world.sectors) + tuple(d.name for d in world.doors)
        self.beliefs = {d.id: d.open_probability for d in world.doors}
        if beliefs:
            self.beliefs.update(beliefs)
        self.hysteresis = hysteresis
        self.goal = tuple(self.index[g] for g in world.goal)
        self.centres: tuple[Point, ...] = tuple(s.centre for s in world.sectors) + tuple(
            d.centre for d in world.doors)
        self.edges: dict[tuple[int, int], _Edge] = {}
        self._failures = {(self.index[a], self.index[b]): c for (a, b), c in (failures or {}).items()
                          if a in self.index and b in self.index}
        self._walls = {}
        a = world.params.a
        for j, d in enumerate(world.doors):
            dv = self.n_sectors + j
            o = self.beliefs[d.id]
            for sid in d.sectors:
                sv = self.index[sid]
                c = world.sectors[sv].clutter
                self._add(sv, dv, (1.0 + c) * (1.0 + math.exp(-a * o)))
                if o > 0.0:
                    self._add(dv, sv, (1.0 / o) * (1.0 + c))
        for s1, s2 in world.links:
            v1, v2 = self.index[s1], self.index[s2]
            c1, c2 = world.sectors[v1].clutter, world.sectors[v2].clutter
            f = 1.0 + 0.5 * (c1 + c2)
            self._add(v1, v2, f)
            self._add(v2, v1, f)
            wall = shared_wall(world.sectors[v1], world.sectors[v2])
            self._walls[(v1, v2)] = self._walls[(v2, v1)] = wall
        self.succ: tuple[tuple[int, ...], ...] = tuple(
            tuple(sorted(j for (i, j) in self.edges if i == v)) for v in range(self.n))
        self._actions = tuple(self._admissible(v) for v in range(self.n))
        # door normal into each of its sectors, for TraverseDoor exit points
        self._exit: dict[tuple[int, int], Point] = {}
        for j, d in enumerate(world.doors):
            dv = self.n_sectors + j
            wall = shared_wall(world.sector(d.sectors[0]), world.sector(d.sectors[1]))
            for sid in d.sectors:
                s = world.sector(sid)
                if wall.axis == "h":
                    sign = 1.0 if s.centre.y > wall.at else -1.0
                    self._exit[(dv, self.index[sid])] = Point(d.cx, d.cy + sign * d.radius)
                else:
                    sign = 1.0 if s.centre.x > wall.at else -1.0
                    self._exit[(dv, self.index[sid])] = Point(d.cx + sign * d.radius, d.cy)

    def _add(self, i: int, j: int, factor: float) -> None:
        c = self._failures.get((i, j), 0)
        if c >= TRIES:
            return
        factor *= 1 + c
        ci, cj = self.centres[i], self.centres[j]
        self.edges[(i, j)] = _Edge(factor, q(math.hypot(cj[0] - ci[0], cj[1] - ci[1]) * factor))

    # ---- vertices -----------------------------------------------------------

    def is_door(self, v: int) -> bool:
        return v >= self.n_sectors

    def door_of(self, v: int):
        return self.doors[v - self.n_sectors]

    def weight(self, i: int, j: int) -> int | None:
        e = self.edges.get((i, j))
        return None if e is None else e.weight

    # ---- min-cost paths -----------------------------------------------------

    @cached_property
    def dist(self) -> np.ndarray:
        """All-pairs min-cost table (int64 nano-units, INF where no path).

        Floyd-Warshall in int64 (no scipy in an agent: issue 18): the weights are exact
        integers, so the table equals scipy's float64 Dijkstra bit for bit (every sum
        stays below 2**53; tests/unit/test_light.py checks it against scipy)."""
        n = self.n
        d = np.full((n, n), _FAR, dtype=np.int64)
        np.fill_diagonal(d, 0)
        for (i, j), e in self.edges.items():
            if i != j:
                d[i, j] = min(int(d[i, j]), e.weight)
        for k in range(n):
            np.minimum(d, d[:, k, None] + d[None, k, :], out=d)
        d[d >= _FAR] = INF
        return d

    def dmin(self, unexplored: frozenset[int], rows=None) -> np.ndarray:
        """D_min (eq. 11): cost to the nearest unexplored goal sector, for every vertex
        (or for the vertices in `rows`, in that order).

        0 for a vertex in `unexplored`; INF where none is reachable (or none is left).
        """
        n = self.n if rows is None else len(rows)
        if not unexplored:
            return np.zeros(n, dtype=np.int64)
        cols = sorted(unexplored)
        sub = self.dist[:, cols] if rows is None else self.dist[np.ix_(list(rows), cols)]
        big = np.iinfo(np.int64).max
        m = np.where(sub == INF, big, sub).min(axis=1)
        return np.where(m == big, INF, m)

    def first_step(self, src: int, dst: int) -> int | None:
        """The first vertex after src on the min-cost path to dst, lowest index on ties."""
        d = self.dist
        if src == dst or d[src, dst] == INF:
            return None
        for v in self.succ[src]:
            if d[v, dst] != INF and self.edges[(src, v)].weight + d[v, dst] == d[src, dst]:
                return v
        return None

    # ---- operators ----------------------------------------------------------

    def _admissible(self, v: int) -> tuple[Action, ...]:
        acts: list[Action] = []
        for j in self.succ[v]:
            if not self.is_door(v) and self.is_door(j):
                acts.append(Action(FD, j))
            elif self.is_door(v):
                acts.append(Action(TD, j))
            else:
                acts.append(Action(GT, j))
        acts.sort(key=lambda a: a.rank_key)
        acts.append(WAIT)
        return tuple(acts)

    def actions(self, v: int) -> tuple[Action, ...]:
        """A_i(x_i) from the operators' preconditions exactly, in canonical order (Wait
        last). The stage game narrows it per stage (shared.core.game: unreachable and
        useless free moves)."""
        return self._actions[v]

    def result(self, v: int, a: Action) -> int:
        """x^{n+1}: the vertex the robot is in after a (eq. 6)."""
        return v if a.is_wait else a.target

    def end_point(self, v: int, a: Action, p: Point) -> Point:
        """Where the straight drive of action a from p ends (reconstruction semantics)."""
        if a.is_wait:
            return Point(p[0], p[1])
        if a.op == FD:
            d = self.door_of(a.target)
            dx, dy = p[0] - d.cx, p[1] - d.cy
            L = math.hypot(dx, dy)
            if L <= d.radius:
                return Point(p[0], p[1])
            return Point(d.cx + d.radius * dx / L, d.cy + d.radius * dy / L)
        if a.op == TD:
            return self._exit[(v, a.target)]
        wall = self._walls[(v, a.target)]
        return wall.nearest(p, self.world.params.portal_clearance)

    def exit_point(self, dv: int, sv: int) -> Point:
        """The point of door dv's rim on sector sv's side, on the door's normal."""
        return self._exit[(dv, sv)]

    def drive(self, v: int, a: Action, p: Point) -> float:
        """Length of the straight drive of action a from p (0 for Wait)."""
        if a.is_wait:
            return 0.0
        end = self.end_point(v, a, p)
        return math.hypot(end[0] - p[0], end[1] - p[1])

    def energy(self, v: int, a: Action, p: Point, mode: str = "physical",
               length: float | None = None) -> int:
        """I_E term of one robot (eq. 9), quantised.

        physical: straight length from p to the end point times the eq. (2) factor of
        (x^n, x^{n+1}); graph: the centre-to-centre weight w(x^n, x^{n+1}).
        """
        if a.is_wait:
            return 0
        e = self.edges[(v, a.target)]
        if mode == "graph":
            return e.weight
        return q((self.drive(v, a, p) if length is None else length) * e.factor)

    def label(self, v: int, a: Action) -> str:
        """The paper's notation: FD(D3,4), TD(D3,4,S3), GT(S7), W()."""
        if a.is_wait:
            return "W()"
        if a.op == FD:
            return f"FD({self.names[a.target]})"
        if a.op == TD:
            return f"TD({self.names[v]},{self.names[a.target]})"
        return f"GT({self.names[a.target]})"

    # ---- localisation -------------------------------------------------------

    def localise(self, p: Point, prev: int | None = None) -> int | None:
        """The vertex of point p: the door whose disc holds it, else the sector.

        Hysteresis: a door is entered inside its radius r and left only beyond
        r + hysteresis, and a point on a shared boundary stays in `prev`. None if p is
        in no sector (outside the workspace).
        """
        if prev is not None and self.is_door(prev):
            d = self.door_of(prev)
            if d.contains(p, d.radius + self.hysteresis):
                return prev
        for j, d in enumerate(self.doors):
            if d.contains(p):
                return self.n_sectors + j
        if prev is not None and not self.is_door(prev) and self.sectors[prev].contains(p):
            return prev
        for i, s in enumerate(self.sectors):
            if s.contains(p):
                return i
        if prev is not None and self.is_door(prev):
            return prev
        return None
