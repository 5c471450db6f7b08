"""Travel time between robot states under the operators' straight drives (beyond the paper).

The logical simulator's clock (`shared.core.logsim`, event mode) runs at unit speed along
the operators' straight drives: FindDoor to the door disc, TraverseDoor to the exit point on
the far side, GoTo to the nearest point of the shared wall (kept `portal_clearance` from its
ends), each from wherever the robot is. The time of a route is therefore not a function of
the sectors alone: it depends on where in a sector the robot stands. This module makes the
times of those drives exact and cheap to look up.

A *state* is (vertex, x_um, y_um): a vertex and a position in micrometres, as stage inputs
carry positions. A *move* is one operator from a sector state (GoTo) or FindDoor followed by
TraverseDoor to the door's other side (one composite move whose first operator is the
FindDoor), and TraverseDoor from a door state. Its weight is

    W = HOPS * (q(drive_1) [+ q(drive_2 + penalty)]) + operators,

integer nano-metres scaled by HOPS (1024) plus the number of operators, so weights add
exactly, a drive of zero length (GoTo back across the wall the robot stands on) still has
weight > 0, and among equal times fewer operators win (no zero-length hops back and forth).
A TraverseDoor through a door the team believes less open than the map says (o below its
prior p, after failed attempts) costs its drive plus the expected extra attempts, f - 1 with
f = p / o, each one pass of the door's disc (its diameter): a penalty of the door alone. (It
scaled the drive by f before; the drive depends on where FindDoor left the robot on the disc,
so at f = 64 a 0.1 m shift of the approach was worth a second, the cheapest route took a
detour back through a neighbouring door to approach straighter, and a physical robot went to
and fro between that door and its corridor for ever.) Doors believed closed (o = 0) have no
TraverseDoor: the model has no edge. At o = p the penalty is 0.0 and the weight is the
drive's alone, bit for bit.

`TimeGraph(model)` builds once per model (world and door beliefs):
- the *closure*: every sector state reachable by moves from every door's exit points, in
  canonical order (vertex, x, y) — rooms are entered only there, corridor states follow
  from them by wall projections, so the closure is small (about 3-4 states per vertex);
- scipy's Dijkstra over the closure (all pairs, C speed; integer weights stay exact in
  float64 below 2**53), and from it, per state and sector, the weight of the *first entry*
  into the sector (`first`) and the state it is entered at (`entry`).
A state outside the closure (a robot's start, a robot mid-drive, and states that follow from
it by GoTo) is *novel*: `reach(state)` runs a Python Dijkstra over the novel states only,
using the closure's tables for every closure state it meets, and returns the same three rows
(first-entry weight, entry state, first operator) for every sector. Results are memoised per
graph; every value is a pure function of (model, state).
"""

from __future__ import annotations

import heapq
import math
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from shared.core.actions import FD, Action
from shared.core.model import Model
from shared.core.quant import q, qpos, unqpos
from shared.core.world import Point

__all__ = ["HOPS", "UNREACHED", "State", "Reach", "TimeGraph", "time_graph", "seconds"]

HOPS = 1024  # weight units per nano-metre; the remainder counts operators
UNREACHED = -1  # weight of a sector no move sequence enters
MAX_CLOSURE = 20_000  # states; beyond, further states are treated as novel
MEMO = 4096  # novel reaches kept per graph

State = tuple[int, int, int]  # (vertex, x_um, y_um)


def seconds(weight: int) -> float:
    """A weight back to time (metres at unit speed), for display and reports."""
    return (weight // HOPS) / 1e9


@dataclass(frozen=True, slots=True)
class Reach:
    """From one state, for every vertex v (only sectors are meaningful): the weight of the
    first entry into v (UNREACHED if none), the state it is entered at, and the first
    operator of such a drive (None when the state is in v already or v is unreached)."""

    first: tuple[int, ...]
    entry: tuple[State | None, ...]
    action: tuple[Action | None, ...]


class TimeGraph:
    """Exact drive times between states of one model; see the module docstring."""

    def __init__(self, model: Model, expected: bool = True):
        self.model = model
        self.expected = expected  # TraverseDoor times count the belief penalty (else: geometry only)
        self._moves: dict[State, tuple[tuple[int, Action, State], ...]] = {}
        self._memo: OrderedDict[State, Reach] = OrderedDict()
        self._rows: dict[int, tuple[list[int], list[int]]] = {}
        seeds = sorted({self._exit(d, w) for d in range(model.n_sectors, model.n)
                        for a in model.actions(d) if not a.is_wait for w in (a.target,)})
        seen = set(seeds)
        todo = list(seeds)
        while todo and len(seen) < MAX_CLOSURE:
            s = todo.pop()
            for _, _, t in self.moves(s):
                if t not in seen:
                    seen.add(t)
                    todo.append(t)
        self.states: tuple[State, ...] = tuple(sorted(seen))
        self.index: dict[State, int] = {s: i for i, s in enumerate(self.states)}
        self._tables()

    # ---- moves --------------------------------------------------------------

    def _exit(self, door: int, sector: int) -> State:
        e = self.model.end_point(door, Action("TD", sector), Point(0.0, 0.0))
        return (sector, qpos(e[0]), qpos(e[1]))

    def _penalty(self, door: int) -> float:
        """Metres a TraverseDoor through `door` costs beyond its drive (module docstring)."""
        if not self.expected:
            return 0.0
        d = self.model.door_of(door)
        o = self.model.beliefs[d.id]
        return (max(1.0, d.open_probability / o) - 1.0) * 2.0 * d.radius

    def moves(self, s: State) -> tuple[tuple[int, Action, State], ...]:
        """(weight, first operator, resulting state) of every move from s, canonical order."""
        out = self._moves.get(s)
        if out is not None:
            return out
        m = self.model
        v = s[0]
        p = Point(unqpos(s[1]), unqpos(s[2]))
        found = []
        for a in m.actions(v):
            if a.is_wait:
                continue
            e = m.end_point(v, a, p)
            d1_m = math.hypot(e[0] - p[0], e[1] - p[1])
            d1 = q(d1_m)
            if m.is_door(v):  # TraverseDoor from a door state
                found.append((HOPS * q(d1_m + self._penalty(v)) + 1,
                              a, (a.target, qpos(e[0]), qpos(e[1]))))
            elif a.op == FD:  # FindDoor, then TraverseDoor to the other side
                for b in m.actions(a.target):
                    if b.is_wait:
                        continue
                    x = m.end_point(a.target, b, e)
                    d2 = math.hypot(x[0] - e[0], x[1] - e[1]) + self._penalty(a.target)
                    found.append((HOPS * (d1 + q(d2)) + 2, a, (b.target, qpos(x[0]), qpos(x[1]))))
            else:  # GoTo across a shared wall
                found.append((HOPS * d1 + 1, a, (a.target, qpos(e[0]), qpos(e[1]))))
        out = tuple(found)
        self._moves[s] = out
        return out

    # ---- the closure's tables -----------------------------------------------

    def _tables(self) -> None:
        m, K = self.model, len(self.states)
        rows, cols, w = [], [], []
        for i, s in enumerate(self.states):
            best: dict[int, int] = {}
            for wt, _, t in self.moves(s):
                j = self.index.get(t)
                if j is not None and (j not in best or wt < best[j]):
                    best[j] = wt
            for j, wt in sorted(best.items()):
                rows.append(i)
                cols.append(j)
                w.append(wt)
        from scipy.sparse import csr_matrix  # here: agents may never need it
        from scipy.sparse.csgraph import dijkstra

        g = csr_matrix((np.asarray(w, dtype=np.float64), (rows, cols)), shape=(K, K))
        d = dijkstra(g, directed=True) if K else np.zeros((0, 0))
        big = np.iinfo(np.int64).max
        dist = np.full(d.shape, big, dtype=np.int64)
        ok = ~np.isinf(d)
        dist[ok] = d[ok].astype(np.int64)  # integer-valued below 2**53: exact
        sector_of = np.asarray([s[0] for s in self.states], dtype=np.int64)
        first = np.full((K, m.n), UNREACHED, dtype=np.int64)
        entry = np.full((K, m.n), -1, dtype=np.int64)
        for v in range(m.n_sectors):
            idx = np.flatnonzero(sector_of == v)
            if not len(idx):
                continue
            sub = dist[:, idx]
            k = np.argmin(sub, axis=1)  # first minimum: lowest state on ties
            val = sub[np.arange(K), k]
            ok = val != big
            first[ok, v] = val[ok]
            entry[ok, v] = idx[k[ok]]
        self.dist = dist
        self.first = first
        self.entry = entry

    # ---- reach --------------------------------------------------------------

    def reach(self, s: State) -> Reach:
        """First-entry weights, entry states and first operators from state s."""
        r = self._memo.get(s)
        if r is not None:
            self._memo.move_to_end(s)
            return r
        r = self._reach(s)
        self._memo[s] = r
        if len(self._memo) > MEMO:
            self._memo.popitem(last=False)
        return r

    def _reach(self, s: State) -> Reach:
        """Dijkstra over novel states from s (s itself is always expanded); every closure
        state met is a leaf whose rest comes from the tables."""
        n = self.model.n
        inf = 1 << 62
        first = [inf] * n
        entry: list[State | None] = [None] * n
        action: list[Action | None] = [None] * n
        leaves: dict[int, tuple[int, int]] = {}  # closure state -> (weight, first-op id)
        acts: list[Action] = []
        best = {s: 0}
        heap = [(0, s, -1)]
        while heap:
            t, u, f = heapq.heappop(heap)
            if best.get(u, inf) < t:
                continue
            v = u[0]
            if t < first[v] or (t == first[v] and u < entry[v]):
                first[v], entry[v], action[v] = t, u, (acts[f] if f >= 0 else None)
            for wt, a, x in self.moves(u):
                t2 = t + wt
                if f < 0:
                    acts.append(a)
                    f2 = len(acts) - 1
                else:
                    f2 = f
                j = self.index.get(x)
                if j is not None:
                    old = leaves.get(j)
                    if old is None or (t2, f2) < old:
                        leaves[j] = (t2, f2)
                    continue
                if t2 < best.get(x, inf):
                    best[x] = t2
                    heapq.heappush(heap, (t2, x, f2))
        if leaves:
            js = sorted(leaves)
            base = np.asarray([leaves[j][0] for j in js], dtype=np.int64)
            fr = self.first[js]  # leaves x vertices
            tot = np.where(fr == UNREACHED, inf, fr + base[:, None])
            k = np.argmin(tot, axis=0)
            val = tot[k, np.arange(n)].tolist()
            ent = self.entry[js][k, np.arange(n)].tolist()
            kl = k.tolist()
            for v in range(self.model.n_sectors):
                t = val[v]
                if t >= inf:
                    continue
                e = self.states[ent[v]]
                # ties: the lower entry state, then the canonical first operator order
                a = acts[leaves[js[kl[v]]][1]]
                if t < first[v] or (t == first[v] and (e, a.rank_key) < (entry[v], _rk(action[v]))):
                    first[v], entry[v], action[v] = t, e, a
        return Reach(tuple(UNREACHED if x >= inf else x for x in first), tuple(entry),
                     tuple(action))

    def row(self, j: int) -> tuple[list[int], list[int]]:
        """Closure state j's first-entry weights and entry states (closure indices) per
        vertex, as Python lists."""
        r = self._rows.get(j)
        if r is None:
            r = self._rows[j] = (self.first[j].tolist(), self.entry[j].tolist())
        return r


def _rk(a: Action | None) -> tuple[int, int]:
    return (-1, -1) if a is None else a.rank_key


_GRAPHS: "weakref.WeakKeyDictionary[Model, dict[bool, TimeGraph]]" = weakref.WeakKeyDictionary()


def time_graph(model: Model, expected: bool = True) -> TimeGraph:
    """The model's TimeGraph, built on first use and kept as long as the model lives."""
    per = _GRAPHS.setdefault(model, {})
    g = per.get(expected)
    if g is None:
        g = per[expected] = TimeGraph(model, expected)
    return g
