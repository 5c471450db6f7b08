"""The topological model M = (V, W) of a world: eq. (2) weights, path tables, operators.

Vertices are indices 0..V-1: sectors in file order, then doors in file order. Weights
are quantised (`shared.core.quant.q`) so every path cost is an exact integer. A `Model` is
built for one world and one set of door beliefs; its all-pairs min-cost table
(`PathTable`) is computed row by row, each row once, when it is first read. Pure Python:
an agent imports no numpy (issue 18); `Model.dist_array` is the same table as a numpy
array for the planners that work on arrays (it imports numpy when first read).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from array import array
from heapq import heappop, heappush

from shared.core.actions import FD, GT, TD, WAIT, Action
from shared.core.quant import q
from shared.core.world import Door, Point, Wall, World, shared_wall

__all__ = ["Model", "PathTable", "ENERGY_MODES", "INF", "TRIES"]

ENERGY_MODES = ("physical", "graph")
INF = -1  # marks "no path" in integer path tables
TRIES = 3  # an edge on which this many actions timed out is left out of the graph
_DMIN_SETS = 4  # unexplored sets whose D_min values a model keeps (Model.dmin)


class PathTable:
    """The all-pairs min-cost table of a weighted digraph: `t[i, j]` is the cost of a
    min-cost path from i to j (an exact int; 0 on the diagonal, INF where there is none),
    `t.row(i)` (or `t[i]`) all of row i, a read-only sequence of ints (an int64 `array`:
    8 bytes a cell, as the numpy table had; a tuple of ints costs five times that).

    Row i is computed the first time it is read, and kept: a stage reads the rows of its
    robots' vertices and their neighbours, not all of them. Integer weights >= 0, so every
    sum is exact and any way of taking the minimum gives the same table (tests check it
    against the numpy Floyd-Warshall it was before, and scipy's Dijkstra). How: vertices
    with at most two edges in and two out, no two of them adjacent (a model's doors), are
    left out of the search: a path through one is an edge of the others, Dijkstra runs
    over the others, a left-out vertex's column is its cheapest in-edge from a row's
    ends and its row the cheapest out-edge onto its successors' rows."""

    __slots__ = ("n", "_hub", "_succ", "_into", "_out", "_rows")

    def __init__(self, n: int, weights: dict[tuple[int, int], int]):
        succ: list[dict[int, int]] = [{} for _ in range(n)]
        pred: list[dict[int, int]] = [{} for _ in range(n)]
        for (i, j), w in weights.items():
            if i != j:
                succ[i][j] = pred[j][i] = w
        hub = [True] * n
        for v in reversed(range(n)):  # doors come last in a model
            if (len(succ[v]) <= 2 and len(pred[v]) <= 2
                    and all(hub[u] for u in (*succ[v], *pred[v]))):
                hub[v] = False
        red: list[dict[int, int]] = [{w: x for w, x in succ[u].items() if hub[w]} if hub[u]
                                     else {} for u in range(n)]
        for v in range(n):
            if not hub[v]:
                for u, a in pred[v].items():
                    for w, b in succ[v].items():
                        if u != w and (w not in red[u] or a + b < red[u][w]):
                            red[u][w] = a + b
        self.n = n
        self._hub = tuple(hub)
        self._succ = tuple(tuple(sorted(r.items())) for r in red)
        self._into = tuple((v, tuple(sorted(pred[v].items()))) for v in range(n) if not hub[v])
        self._out = tuple(() if hub[v] else tuple(sorted(succ[v].items())) for v in range(n))
        self._rows: list[array | None] = [None] * n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, ij):
        if isinstance(ij, tuple):
            i, j = ij
            return (self._rows[i] or self.row(i))[j]
        return self.row(ij)

    def row(self, i: int) -> array:
        """Row i: the cost from i to every vertex."""
        r = self._rows[i]
        if r is None:
            i = range(self.n)[i]
            r = self._rows[i] = self._from_hub(i) if self._hub[i] else self._from_leaf(i)
        return r

    def rows(self) -> tuple[array, ...]:
        """Every row (the whole table)."""
        return tuple(self.row(i) for i in range(self.n))

    def _from_hub(self, src: int) -> array:
        succ = self._succ
        best = [INF] * self.n
        best[src] = 0
        heap = [(0, src)]
        while heap:
            d, u = heappop(heap)
            if d > best[u]:
                continue  # a stale entry: u was reached cheaper since
            for v, w in succ[u]:
                nd = d + w
                b = best[v]
                if b == INF or nd < b:
                    best[v] = nd
                    heappush(heap, (nd, v))
        for v, into in self._into:  # a left-out vertex is entered from a hub
            m = INF
            for u, w in into:
                d = best[u]
                if d != INF and (m == INF or d + w < m):
                    m = d + w
            best[v] = m
        return array("q", best)

    def _from_leaf(self, src: int) -> array:
        best = [INF] * self.n
        for v, w in self._out[src]:  # a left-out vertex is left onto a hub
            for t, d in enumerate(self.row(v)):
                if d != INF and (best[t] == INF or w + d < best[t]):
                    best[t] = w + d
        best[src] = 0
        return array("q", best)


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
        self._dmin_memos: dict[frozenset[int], dict[int, int]] = {}  # Model.dmin
        self._ends, self._energy_rows = {}, {}  # per (vertex, action) / vertex: _end_of, energies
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

    @cached_property
    def doors_at(self) -> tuple[tuple[Door, ...], ...]:
        """Per sector: the doors on its walls."""
        return tuple(tuple(d for d in self.doors if s.id in d.sectors) for s in self.sectors)

    @cached_property
    def portals(self) -> tuple[tuple[Wall, ...], ...]:
        """Per sector: the walls it shares open with a linked sector."""
        return tuple(tuple(w for (a, _), w in self._walls.items() if a == v)
                     for v in range(self.n_sectors))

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
    def dist(self) -> PathTable:
        """All-pairs min-cost table (int nano-units, INF where no path): `dist[i, j]`."""
        return PathTable(self.n, {e: x.weight for e, x in self.edges.items()})

    @cached_property
    def dist_array(self):
        """`dist` as an (n, n) int64 numpy array, for the planners that work on arrays
        (baselines; imports numpy, which an agent running `game` never does)."""
        import numpy as np

        return np.array(self.dist.rows(), dtype=np.int64).reshape(self.n, self.n)

    def dmin(self, unexplored: frozenset[int], rows=None) -> tuple[int, ...]:
        """D_min (eq. 11): cost to the nearest unexplored goal sector, for every vertex
        (or for the vertices in `rows`, in that order).

        0 for a vertex in `unexplored`; INF where none is reachable (or none is left).
        """
        rows = range(self.n) if rows is None else rows
        if not unexplored:
            return (0,) * len(rows)
        memo = self._dmin_memo(unexplored)
        cols = None
        out = []
        for v in rows:
            d = memo.get(v)
            if d is None:
                cols = cols or sorted(unexplored)
                r = self.dist.row(v)
                d = memo[v] = min((r[u] for u in cols if r[u] != INF), default=INF)
            out.append(d)
        return tuple(out)

    def _dmin_memo(self, unexplored: frozenset[int]) -> dict[int, int]:
        """The D_min values known for this unexplored set (vertex -> value): a stage asks
        for the same ones as the stage before until a sector is visited. The newest
        _DMIN_SETS sets are kept."""
        memos = self._dmin_memos
        memo = memos.pop(unexplored, None)
        if memo is None:
            memo = {}
            while len(memos) >= _DMIN_SETS:
                del memos[next(iter(memos))]
        memos[unexplored] = memo  # the newest last
        return memo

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
        kind, g = self._end_of(v, a)
        return Point(*_drive_end(kind, g, p[0], p[1]))

    def _end_of(self, v: int, a: Action) -> tuple:
        """How action a's straight drive from v ends, as `_drive_end` takes it: FindDoor
        at the door's rim towards the robot (where it is, inside the disc), TraverseDoor
        at the exit point, GoTo at the shared wall's point nearest the robot, kept
        portal_clearance from the wall's ends; Wait where it is."""
        end = self._ends.get((v, a))
        if end is None:
            if a.is_wait:
                end = (_STAY, None)
            elif a.op == FD:
                d = self.door_of(a.target)
                end = (_DISC, (d.cx, d.cy, d.radius))
            elif a.op == TD:
                end = (_POINT, tuple(self._exit[(v, a.target)]))
            else:
                w = self._walls[(v, a.target)]
                end = (_WALL, (w.axis == "h", w.at, *w.span(self.world.params.portal_clearance)))
            self._ends[(v, a)] = end
        return end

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

    def energies(self, v: int, p: Point, mode: str = "physical") -> list[int]:
        """`energy` of every action of `actions(v)` from p, in that order: the stage
        game's inner loop, one pass with the edges and end geometry looked up once."""
        rows = self._energy_rows.get(v)
        if rows is None:
            built = []
            for a in self.actions(v):
                e = None if a.is_wait else self.edges[(v, a.target)]
                built.append((0.0, 0, None) if e is None else
                             (e.factor, e.weight, self._end_of(v, a)))
            rows = self._energy_rows[v] = tuple(built)
        if mode == "graph":
            return [w for _, w, _ in rows]
        px, py = p[0], p[1]
        out = []
        for factor, _, end in rows:
            if end is None:
                out.append(0)
            else:
                ex, ey = _drive_end(end[0], end[1], px, py)
                out.append(q(math.hypot(ex - px, ey - py) * factor))
        return out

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


_STAY, _DISC, _POINT, _WALL = range(4)  # how a straight drive ends (Model._end_of)


def _drive_end(kind: int, g, px: float, py: float) -> tuple[float, float]:
    """The end of a straight drive from (px, py): the one geometry of end points and
    energies (Model._end_of says which kind and its parameters)."""
    if kind == _DISC:
        cx, cy, r = g
        dx, dy = px - cx, py - cy
        L = math.hypot(dx, dy)
        if L <= r:
            return px, py
        return cx + r * dx / L, cy + r * dy / L
    if kind == _POINT:
        return g
    if kind == _WALL:
        h, at, lo, hi = g
        return (min(max(px, lo), hi), at) if h else (at, min(max(py, lo), hi))
    return px, py
