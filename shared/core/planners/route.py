"""`route`: the team game whose I_D is the robot's remaining route (beyond the paper).

The paper's stage cost I = -I_R + I_E + I_D scores a joint action by what it earns now and
by D_min, the cost to the *nearest* unexplored sector (eq. 11): a one-step horizon with no
notion of time. With a known map, exploring every goal sector as fast as possible is a
min-max multi-robot routing problem. `route` plays the team game whose cost is

    J(a_1..a_N) = max_i [ t_i(a_i) + I_D,i(x_i^{n+1}) ],

t_i the time of robot i's operator and I_D,i its *remaining route*: the time, from where
a_i leaves the robot, of the open route over the unexplored goal sectors the team assigns
to it. Minimising J over the joint action and the routes together is the routing problem
below; every robot takes the first operator of its route. All robots share J (a team game),
so its minimum is a Nash equilibrium (eq. 12) of it, as the paper's team optimum is of I.
The reward term has no place here: every goal sector is entered exactly once by
construction, and time, not energy, is the cost (energy is reported beside it).

Problem (per stage). Robots start at their stage states (vertex and micrometre position,
`shared.core.planners.timegraph`); the goals are the unexplored goal sectors some robot can
reach. Every goal goes to one robot, each robot's goals are ordered (open routes, no return),
and a route's weight is the chain of exact first-entry weights: from the robot's state to
its first goal, entered at some state, from that state to the next goal, and so on (a goal
entered on the way costs nothing more). Objective: the leximax order of the routes' weights
(the longest route first, then the second longest, ...), compared as exact integers; a
weight is HOPS * nano-metres + operators (timegraph). Door beliefs: a door believed closed
(o = 0) is excluded (the model has no edge through it); a door believed less open than the
map's prior (after failed traversals) adds the expected extra attempts to its TraverseDoor
(a penalty of the door, the same from every approach: `timegraph`).

Solver. At most EXACT_GOALS goals: exact (`exact`: a Held-Karp table over the problem's
states and the subset DP over covers, for (max, sum) of route weights). More: an own local
search (`_Search`; measurements in benchmarks/README.md):
1. two constructions: list scheduling (the robot that can enter some goal earliest extends
   its route) and route-first-cluster-second (robot 1's nearest-neighbour tour cut into
   consecutive pieces by a min-max DP), and for a team of at most INSERTION_ROBOTS a third,
   farthest insertion (for one robot the first two are the same nearest-neighbour tour, and
   its descent, which has no other route to move goals to, got stuck often enough that
   consecutive stages' searches alternated between two routes and the robot between two
   places: 4 of 60 one-robot runs on medium offices hit the stage cap; measured in
   benchmarks/results/quality.md), each improved by
2. a descent with exact route evaluation over granular neighbourhoods: relocate a goal
   (before near successors, after near predecessors, first or last on any route, anywhere
   on a short own route) or a segment of two (near places only), swap two near goals,
   exchange route tails (2-opt*), reverse a segment; first improvement, goals in index
   order, don't-look bits;
3. iterated local search from the better one: up to KICKS ruin-and-recreate kicks (remove a
   goal, half of the time one of the longest route, and up to RUIN - 1 of its nearest
   goals; reinsert each where the longest route grows least) drawn from a splitmix64
   generator with a constant seed, each followed by the descent; the best solution is
   kept, and the search stops after PATIENCE kicks in a row that do not improve it.
The effort is bounded by counts (kicks, patience, BUDGET route evaluations), never by a
clock, and every choice is an integer comparison in a fixed order: the same stage input
gives the same routes, bit for bit, on every machine. Finally the sectors a route enters
on the way anyway are placed canonically (`canonical`).

Commitment. A stage that brings no new visit, belief or membership carries every member's
route of the stage before (`Member.route`, relayed by the coordinator from the agents'
statuses; the logical simulator does the same); while those still cover the problem they
are the stage's routes (`committed`), so the robots keep their routes between visits
(the search from the robots' new positions found other routes at 11 % of such stages) and
those stages cost no search. A member in the middle of an operator (`Member.doing`: it did
not finish at the stage's event) finishes it first; its route starts where it ends. So every
path is a chain of whole operators, as the offline optimum's (`optimal`) and the lower
bounds' are, and no run can beat them (a robot re-deciding mid-drive took bent paths those
models have no states for: 12 of 480 teams beat them by up to 0.9 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.core.actions import FD, WAIT, Action
from shared.core.planners.base import Choice, Context
from shared.core.planners.timegraph import HOPS, UNREACHED, State, time_graph
from shared.core.quant import q, qpos, unqpos
from shared.core.world import Point

__all__ = ["BUDGET", "KICKS", "RUIN", "EXACT_GOALS", "Problem", "build", "solve", "exact",
           "route_weights", "essential", "canonical", "committed", "doing", "routes_of", "plan_route"]

BUDGET = 60_000  # route evaluations per stage at most (constructions and descents included)
KICKS = 60  # ruin-and-recreate kicks at most
RUIN = 6  # goals removed by a kick at most
PATIENCE = 20  # kicks in a row without improvement before the search stops
EXACT_GOALS = 8  # at most this many goals: the exact subset DP
INSERTION_ROBOTS = 1  # teams this small: farthest insertion is a third start
OWN = 12  # routes this short: a goal may move to any place of its own route
NEAR = 5  # granular neighbourhoods: nearest goals (and robots) per goal
_FAR = 1 << 55  # the weight of a goal a state cannot reach
_SEED = 0x9E3779B97F4A7C15
_SEGS = (1, 2)  # relocated segment lengths (3 was measured: no better, 10 % more work)


@dataclass(frozen=True, slots=True)
class Problem:
    """One stage's routing problem in local indices.

    starts[i]: robot i's state id; W[s][g]: first-entry weight of goal g from state id s
    (_FAR if unreachable); E[s][g]: the state id g is entered at from s; goals: the goal
    sectors' vertex indices, goal g = goals[g]."""

    starts: tuple[int, ...]
    W: tuple[tuple[int, ...], ...]
    E: tuple[tuple[int, ...], ...]
    goals: tuple[int, ...]


def doing(ctx: Context, i: int) -> Action | None:
    """Member i's operator in progress (`Member.doing`), when it is still one of the
    operators its vertex admits and not finished; else None (the member decides afresh)."""
    d = ctx.stage.members[i].doing
    op, _, tid = d.partition(" ")
    t = ctx.model.index.get(tid) if d else None
    if t is None or t == ctx.verts[i]:
        return None
    a = Action(op, t)
    return a if a in ctx.model.actions(ctx.verts[i]) else None


def _finish(tg, s: State, a: Action) -> tuple[State, int]:
    """The state operator `a` in progress from state s ends at, and the weight of the
    drive left (FindDoor alone: the time graph's FindDoor moves go on through the door)."""
    if a.op == FD:
        m = tg.model
        p = Point(unqpos(s[1]), unqpos(s[2]))
        e = m.end_point(s[0], a, p)
        return (a.target, qpos(e[0]), qpos(e[1])), HOPS * q(math.hypot(e[0] - p[0], e[1] - p[1])) + 1
    w, _, x = next(mv for mv in tg.moves(s) if mv[1] == a)
    return x, w


def build(ctx: Context, expected: bool = True) -> tuple[Problem, list]:
    """The stage's Problem, and per robot its Reach (for the first operators). A member in
    the middle of an operator (`doing`) starts where that operator ends: its start row is
    that state's, every weight plus the drive left, so its routes pay for the drive once."""
    tg = time_graph(ctx.model, expected)
    starts_st: list[State] = []
    left: list[int] = []
    for i, x in enumerate(ctx.stage.members):
        s = (ctx.verts[i], x.x_um, x.y_um)
        a = doing(ctx, i)
        s, w = (s, 0) if a is None else _finish(tg, s, a)
        starts_st.append(s)
        left.append(w)
    reaches = [tg.reach(s) for s in starts_st]
    goals = tuple(g for g in sorted(ctx.unexplored)
                  if any(r.first[g] != UNREACHED for r in reaches))
    ids: dict[State, int] = {}
    states: list[State] = []
    W: list[tuple[int, ...]] = []
    E: list[tuple[int, ...]] = []

    def lid(s: State) -> int:
        k = ids.get(s)
        if k is None:
            k = ids[s] = len(states)
            states.append(s)
        return k

    starts = [lid(s) for s in starts_st]
    known = dict(zip(starts_st, reaches))
    k = 0
    while k < len(states):  # every state some goal is entered at, from every such state
        s = states[k]
        j = tg.index.get(s)
        if j is not None and s not in known:
            fr, en = tg.row(j)
            W.append(tuple(_FAR if fr[g] == UNREACHED else fr[g] for g in goals))
            E.append(tuple(lid(tg.states[en[g]]) if fr[g] != UNREACHED else k for g in goals))
        else:
            r = known.get(s) or tg.reach(s)
            W.append(tuple(_FAR if r.first[g] == UNREACHED else r.first[g] for g in goals))
            E.append(tuple(lid(r.entry[g]) if r.first[g] != UNREACHED else k for g in goals))
        k += 1
    for i, w in enumerate(left):
        if w:  # a start of its own: the end state's row, each weight plus the drive left
            W.append(tuple(_FAR if x >= _FAR else x + w for x in W[starts[i]]))
            E.append(E[starts[i]])
            starts[i] = len(W) - 1
    return Problem(tuple(starts), tuple(W), tuple(E), goals), reaches


class _Search:
    """The local search of one Problem (module docstring), objective leximax.

    Routes are lists of goal indices, one per robot, with their weights (`costs`) and,
    per route, the state before each goal and the weight so far (`ps`, `pc`), so a
    changed route is walked only from its first change, and only until its state meets
    the old route's state again (from there on the old weights hold)."""

    def __init__(self, p: Problem, budget: int):
        self.W, self.E, self.S = p.W, p.E, p.starts
        self.n = len(p.starts)
        self.G = len(p.goals)
        self.budget = budget
        self.rng = _SEED
        self._neighbours()

    def _neighbours(self) -> None:
        """Granular neighbourhoods: per goal its NEAR nearest goals out and in (first-entry
        weight from the goal's canonical entry state: the one its nearest robot enters it
        at)."""
        W, E, S, G = self.W, self.E, self.S, self.G
        canon = []
        for g in range(G):
            i = min(range(self.n), key=lambda i: (W[S[i]][g], i))
            canon.append(E[S[i]][g])
        k = min(NEAR, G - 1)
        self.out = [sorted((h for h in range(G) if h != g), key=lambda h: (W[canon[g]][h], h))[:k]
                    for g in range(G)]
        self.inn = [sorted((h for h in range(G) if h != g), key=lambda h: (W[canon[h]][g], h))[:k]
                    for g in range(G)]

    def _rand(self, n: int) -> int:
        """splitmix64: an integer in [0, n)."""
        self.rng = (self.rng + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
        z = self.rng
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
        return (z ^ (z >> 31)) % n

    # ---- routes and their weights -------------------------------------------

    def load(self, routes: list[list[int]]) -> None:
        self.routes = [list(r) for r in routes]
        self.ps: list[list[int]] = [[] for _ in range(self.n)]
        self.pc: list[list[int]] = [[] for _ in range(self.n)]
        self.costs = [0] * self.n
        self.where: dict[int, int] = {}
        self.pos: dict[int, int] = {}
        for i in range(self.n):
            self._refresh(i)
        self._set()

    def _refresh(self, i: int) -> None:
        W, E = self.W, self.E
        s, w = self.S[i], 0
        ps, pc = [s], [0]
        for k, g in enumerate(self.routes[i]):
            w += W[s][g]
            s = E[s][g]
            ps.append(s)
            pc.append(w)
            self.where[g] = i
            self.pos[g] = k
        self.ps[i], self.pc[i], self.costs[i] = ps, pc, w

    def _set(self) -> None:
        self.M = max(self.costs)
        self.vec = sorted(self.costs, reverse=True)

    def key(self) -> list[int]:
        """The objective: route weights sorted from the longest down (leximax)."""
        return self.vec

    def walk(self, i: int, new: list[int], k0: int, t0: int, shift: int, limit: int) -> int:
        """Weight of route i changed to `new`, which equals the old route before k0 and
        from t0 on equals it shifted (new[j] == old[j - shift]); _FAR above `limit`."""
        self.budget -= 1
        W, E = self.W, self.E
        ps, pc = self.ps[i], self.pc[i]
        s, w = ps[k0], pc[k0]
        for j in range(k0, len(new)):
            if j >= t0 and s == ps[j - shift]:
                w += pc[-1] - pc[j - shift]
                return w if w <= limit else _FAR
            g = new[j]
            w += W[s][g]
            if w > limit:
                return _FAR
            s = E[s][g]
        return w

    def insert_cost(self, b: int, q: int, seg: list[int], limit: int) -> int:
        """Weight of route b with `seg` inserted before position q (no list is built);
        _FAR above `limit`."""
        self.budget -= 1
        W, E = self.W, self.E
        ps, pc, rb = self.ps[b], self.pc[b], self.routes[b]
        s, w = ps[q], pc[q]
        for g in seg:
            w += W[s][g]
            if w > limit:
                return _FAR
            s = E[s][g]
        for j in range(q, len(rb)):
            if s == ps[j]:
                w += pc[-1] - pc[j]
                return w if w <= limit else _FAR
            g = rb[j]
            w += W[s][g]
            if w > limit:
                return _FAR
            s = E[s][g]
        return w

    def _gain(self, a: int, ca: int, b: int = -1, cb: int = 0) -> bool:
        """Whether routes a (and b) at new weights ca (cb) make the team's weights smaller
        in the leximax order (sorted from the longest route down, compared
        lexicographically): a shorter longest route, else a shorter second, and so on."""
        if ca > self.M or cb > self.M:
            return False
        if ca >= self.costs[a] and (b < 0 or cb >= self.costs[b]):
            return False  # no weight went down: the sorted weights cannot either
        new = list(self.costs)
        new[a] = ca
        if b >= 0:
            new[b] = cb
        new.sort(reverse=True)
        return new < self.vec

    def _apply(self, a: int, na: list[int], b: int = -1, nb: list[int] | None = None) -> set[int]:
        """Set route a (and b); the goals around the changes (to look at again)."""
        out = _changed(self.routes[a], na)
        self.routes[a] = na
        self._refresh(a)
        if b >= 0:
            out |= _changed(self.routes[b], nb)
            self.routes[b] = nb
            self._refresh(b)
        self._set()
        return out

    # ---- construction -------------------------------------------------------

    def construct(self) -> list[list[int]]:
        """List scheduling: the robot that can enter a goal earliest extends its route."""
        W, E = self.W, self.E
        n = self.n
        routes: list[list[int]] = [[] for _ in range(n)]
        at = list(self.S)
        t = [0] * n
        left = list(range(self.G))
        while left:
            best = None
            for i in range(n):
                row, ti = W[at[i]], t[i]
                for g in left:
                    key = (ti + row[g], i, g)
                    if best is None or key < best:
                        best = key
            _, i, g = best
            routes[i].append(g)
            t[i] += W[at[i]][g]
            at[i] = E[at[i]][g]
            left.remove(g)
        return routes

    def insertion(self) -> list[list[int]]:
        """Farthest insertion: goals in decreasing order of their least first-entry weight
        from any robot (ties: index), each inserted at the place of every route where the
        team's longest route grows least, then its own route (ties: robot, place)."""
        W, S = self.W, self.S
        self.load([[] for _ in range(self.n)])
        order = sorted(range(self.G), key=lambda g: (-min(W[s][g] for s in S), g))
        for g in order:
            self._insert_best(g, [(b, q) for b in range(self.n)
                                  for q in range(len(self.routes[b]) + 1)])
        return [list(r) for r in self.routes]

    def _insert_best(self, g: int, places) -> None:
        """Insert goal g at the place (b, q) where the team's longest route grows least
        (then g's own route, then the place)."""
        best = None
        top = sorted(((c, j) for j, c in enumerate(self.costs)), reverse=True)[:2]
        for b, q in places:
            others = next((c for c, j in top if j != b), 0)
            cb = self.insert_cost(b, q, [g], _FAR)
            key = (max(others, cb), cb - self.costs[b], b, q)
            if best is None or key < best:
                best = key
        _, _, b, q = best
        self.routes[b] = self.routes[b][:q] + [g] + self.routes[b][q:]
        self._refresh(b)

    # ---- descent ------------------------------------------------------------

    def descend(self, active: set[int]) -> None:
        """Improving moves around the active goals (first improvement, goals in index
        order, round robin) until no goal is active or the budget is spent."""
        while active and self.budget > 0:
            for g in sorted(active):
                if self.budget <= 0:
                    return
                touched = (self._relocate(g) or self._swap(g) or self._tails(g)
                           or self._reverse(g))
                if touched is None:
                    active.discard(g)
                    continue
                active |= touched

    def _places(self, g: int, wide: bool = True) -> list[tuple[int, int]]:
        """Candidate (route, position) places for goal g: before its near successors,
        after its near predecessors and, when `wide`, first and last on every route and
        anywhere on its own route when that is short."""
        where, routes = self.where, self.routes
        out = []
        pos = self.pos
        for h in self.out[g]:
            out.append((where[h], pos[h]))
        for h in self.inn[g]:
            out.append((where[h], pos[h] + 1))
        if not wide:
            return sorted(set(out))
        for b in range(self.n):
            out.append((b, 0))
            out.append((b, len(routes[b])))
        a = where[g]
        if len(routes[a]) <= OWN:
            out.extend((a, q) for q in range(len(routes[a]) + 1))
        return sorted(set(out))

    def _open_places(self, g: int, unrouted) -> list[tuple[int, int]]:
        """Places for a goal on no route (a kick's): before its near successors and after
        its near predecessors that are on routes, first and last on every route."""
        out = []
        for h in self.out[g]:
            if h not in unrouted:
                out.append((self.where[h], self.pos[h]))
        for h in self.inn[g]:
            if h not in unrouted:
                out.append((self.where[h], self.pos[h] + 1))
        for b in range(self.n):
            out.append((b, 0))
            out.append((b, len(self.routes[b])))
        return sorted(set(out))

    def _relocate(self, g):
        """Move g, or the segment of 2-3 goals it starts, to another place. Improving the
        leximax order needs the larger of the two new weights to be at most the larger of
        the two old ones, which bounds every walk."""
        a = self.where[g]
        ra = self.routes[a]
        p = self.pos[g]
        places = self._places(g)
        near = None
        costs = self.costs
        for L in _SEGS:
            if p + L > len(ra):
                break
            if L == 2:  # segments: the granular places only
                near = set(self._places(g, wide=False))
            seg = ra[p:p + L]
            rest = ra[:p] + ra[p + L:]
            crest = self.walk(a, rest, p, p, -L, costs[a])
            for b, q in places:
                if near is not None and (b, q) not in near:
                    continue
                if b == a:
                    if p <= q <= p + L:
                        continue  # the segment's own place
                    q2 = q if q < p else q - L
                    nb = rest[:q2] + seg + rest[q2:]
                    cb = self.walk(a, nb, min(p, q2), max(p, q2) + L, 0, costs[a] - 1)
                    if cb < _FAR and self._gain(a, cb):
                        return self._apply(a, nb)
                else:
                    if crest >= _FAR:
                        continue
                    cb = self.insert_cost(b, q, seg, max(costs[a], costs[b]))
                    if cb < _FAR and self._gain(a, crest, b, cb):
                        rb = self.routes[b]
                        return self._apply(a, rest, b, rb[:q] + seg + rb[q:])
                if self.budget <= 0:
                    return None
        return None

    def _swap(self, g):
        a = self.where[g]
        p = self.pos[g]
        for h in sorted(set(self.out[g]) | set(self.inn[g])):
            b = self.where[h]
            if b == a:
                continue
            q = self.pos[h]
            na = self.routes[a][:p] + [h] + self.routes[a][p + 1:]
            ca = self.walk(a, na, p, p + 1, 0, self.M)
            if ca >= _FAR:
                continue
            nb = self.routes[b][:q] + [g] + self.routes[b][q + 1:]
            cb = self.walk(b, nb, q, q + 1, 0, self.M)
            if cb < _FAR and self._gain(a, ca, b, cb):
                return self._apply(a, na, b, nb)
            if self.budget <= 0:
                return None
        return None

    def _tails(self, g):
        """2-opt*: the tail after g swapped with the tail of another route that starts at
        one of g's near successors."""
        a = self.where[g]
        ra = self.routes[a]
        p = self.pos[g] + 1
        for h in self.out[g]:
            b = self.where[h]
            if b == a:
                continue
            rb = self.routes[b]
            q = self.pos[h]
            na, nb = ra[:p] + rb[q:], rb[:q] + ra[p:]
            ca = self.walk(a, na, p, len(na), 0, self.M)
            if ca >= _FAR:
                continue
            cb = self.walk(b, nb, q, len(nb), 0, self.M)
            if cb < _FAR and self._gain(a, ca, b, cb):
                return self._apply(a, na, b, nb)
            if self.budget <= 0:
                return None
        return None

    def _reverse(self, g):
        """Reverse a segment of g's route that starts or ends at g."""
        a = self.where[g]
        ra = self.routes[a]
        p = self.pos[g]
        spans = [(p, q) for q in range(p + 2, len(ra) + 1)] + [(s, p + 1) for s in range(p - 1)]
        for s, e in spans:
            na = ra[:s] + ra[s:e][::-1] + ra[e:]
            ca = self.walk(a, na, s, e, 0, self.M)
            if ca < _FAR and self._gain(a, ca):
                return self._apply(a, na)
            if self.budget <= 0:
                return None
        return None

    # ---- kicks --------------------------------------------------------------

    def kick(self) -> set[int]:
        """Ruin and recreate: remove a random goal (half of the time one of the longest
        route) and up to RUIN - 1 of its nearest goals, reinsert each (in random order) at
        the place among its candidates where the longest route grows least, then its own
        route; returns the goals around the changes."""
        if self._rand(2):
            seed = self._rand(self.G)
        else:  # a goal of the longest route
            top = min(range(self.n), key=lambda i: (-self.costs[i], i))
            seed = self.routes[top][self._rand(len(self.routes[top]))]
        k = self._rand(min(RUIN, self.G))
        out = [seed] + self.out[seed][:k]
        before = [list(r) for r in self.routes]
        for i in sorted({self.where[g] for g in out}):
            self.routes[i] = [g for g in self.routes[i] if g not in out]
            self._refresh(i)
        for g in sorted(out, key=lambda g: (self._rand(1 << 30), g)):
            self._insert_best(g, self._open_places(g, out))
            out = [h for h in out if h != g]
        self._set()
        got: set[int] = set()
        for old, new in zip(before, self.routes):
            got |= _changed(old, new)
        return got

    def split(self) -> list[list[int]]:
        """Route first, cluster second: robot 1's nearest-neighbour tour over every goal,
        cut into consecutive pieces, piece k to robot k, the cuts chosen (a DP over the
        cut points) to minimise the longest route."""
        W, E, n, G = self.W, self.E, self.n, self.G
        tour, s, left = [], self.S[0], set(range(G))
        while left:
            g = min(left, key=lambda h: (W[s][h], h))
            tour.append(g)
            s = E[s][g]
            left.discard(g)
        inf = _FAR * 4
        F = [0] + [inf] * G
        cut: list[list[int]] = []
        for i in range(n):
            # piece weights of robot i: c[j1][j2] for tour[j1:j2]
            F2, ch = list(F), list(range(G + 1))
            for j1 in range(G):
                if F[j1] >= inf:
                    continue
                s, w = self.S[i], 0
                for j2 in range(j1 + 1, G + 1):
                    g = tour[j2 - 1]
                    w += W[s][g]
                    s = E[s][g]
                    v = max(F[j1], w)
                    if v < F2[j2]:
                        F2[j2], ch[j2] = v, j1
            F = F2
            cut.append(ch)
        routes: list[list[int]] = [[] for _ in range(n)]
        j = G
        for i in range(n - 1, -1, -1):
            j1 = cut[i][j]
            routes[i] = tour[j1:j]
            j = j1
        return routes

    def run(self) -> list[list[int]]:
        best, bkey = None, None
        starts = [self.construct(), self.split()]
        if self.n <= INSERTION_ROBOTS:
            starts.append(self.insertion())
        for start in starts:
            self.load(start)
            self.descend(set(range(self.G)))
            key = self.key()
            if bkey is None or key < bkey:
                best, bkey = [list(r) for r in self.routes], key
        if self.G < 2:
            return best
        idle = 0
        for _ in range(KICKS):
            if self.budget <= 0 or idle >= PATIENCE:
                break
            self.load(best)
            self.descend(self.kick())
            key = self.key()
            if key < bkey:
                idle = 0
                best, bkey = [list(r) for r in self.routes], key
            else:
                idle += 1
        return best


def _changed(old: list[int], new: list[int]) -> set[int]:
    """The goals of `new` from one before its first difference with `old` to one after
    its last (nothing if they are equal)."""
    if old == new:
        return set()
    k = 0
    while k < len(old) and k < len(new) and old[k] == new[k]:
        k += 1
    t = 0
    while t < len(old) - k and t < len(new) - k and old[-1 - t] == new[-1 - t]:
        t += 1
    return set(new[max(0, k - 1):len(new) - t + 1]) | set(old[max(0, k - 1):len(old) - t + 1])


def _pairs(G: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every (Y, X) with X a subset of Y over G bits, grouped by Y (ascending), X
    descending within a group; each group's start index; each pair's position."""
    got = _PAIRS.get(G)
    if got is None:
        ys, xs, starts = [], [], []
        for y in range(1 << G):
            starts.append(len(ys))
            x = y
            while True:
                ys.append(y)
                xs.append(x)
                if x == 0:
                    break
                x = (x - 1) & y
        py = np.asarray(ys, np.int64)
        got = _PAIRS[G] = (py, np.asarray(xs, np.int64), np.asarray(starts, np.int64),
                           np.arange(len(ys), dtype=np.int64))
    return got


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _group_argmin(vals: np.ndarray, groups: np.ndarray, starts: np.ndarray,
                  pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group of consecutive values (group ids `groups`, first indices `starts`): the
    minimum and the index of its first occurrence."""
    mins = np.minimum.reduceat(vals, starts)
    at = np.minimum.reduceat(np.where(vals == mins[groups], pos, len(vals)), starts)
    return mins, at


def _held_karp(p: Problem):
    """(H, arg): H[e, Y], the least chain weight entering every goal of Y from local
    state e, and the goal entered first on that chain."""
    G, L = len(p.goals), len(p.W)
    full = (1 << G) - 1
    W = np.asarray(p.W, dtype=np.int64).reshape(L, G)
    E = np.asarray(p.E, dtype=np.int64).reshape(L, G)
    big = np.int64(1 << 60)
    H = np.zeros((L, full + 1), dtype=np.int64)
    arg = np.full((L, full + 1), -1, dtype=np.int64)
    masks = np.arange(full + 1)
    pop = np.asarray([bin(y).count("1") for y in range(full + 1)])
    for k in range(1, G + 1):
        ys = masks[pop == k]
        best = np.full((L, len(ys)), big, dtype=np.int64)
        barg = np.full((L, len(ys)), -1, dtype=np.int64)
        for h in range(G):
            sel = (ys >> h) & 1 == 1
            if not sel.any():
                continue
            cols = np.flatnonzero(sel)
            rest = ys[sel] ^ (1 << h)
            cand = W[:, h][:, None] + H[E[:, h][:, None], rest[None, :]]
            cur = best[:, cols]
            better = cand < cur
            best[:, cols] = np.where(better, cand, cur)
            barg[:, cols] = np.where(better, h, barg[:, cols])
        H[:, ys] = np.minimum(best, big)
        arg[:, ys] = barg
    return H, arg


def exact(p: Problem) -> list[list[int]]:
    """The minimum of (max route weight, sum of route weights) over all assignments and
    orders, for few goals (the time is 3^G per robot).

    H[e, Y] is the least chain weight that enters every goal of Y from local state e
    (a Held-Karp table over the problem's states, exact for the chain: the state a goal
    is entered at is part of the table's index). A robot's table is H at its start; the
    team minimum is the subset DP over covers (as `optimal.team_optimum`), first for the
    max, then, among covers that keep it, for the sum. Ties: the first minimum of a fixed
    enumeration order."""
    G = len(p.goals)
    full = (1 << G) - 1
    big = np.int64(1 << 60)
    H, arg = _held_karp(p)
    T = H[list(p.starts)]  # robots x subsets
    PY, PX, starts, pos = _pairs(G)
    n = len(p.starts)

    def cover(combine, limit=None):
        F = np.full(full + 1, big, dtype=np.int64)
        F[0] = 0
        picks = []
        for i in range(n):
            t = T[i] if limit is None else np.where(T[i] <= limit, T[i], big)
            vals = combine(F[PY ^ PX], t[PX])
            mins, at = _group_argmin(np.minimum(vals, big), PY, starts, pos)
            F = mins
            picks.append(PX[at])
        return F, picks

    F, _ = cover(np.maximum)
    span = int(F[full])
    F, picks = cover(np.add, span)
    return _unwind(p, picks, arg, full)


def _unwind(p: Problem, picks, arg, full: int) -> list[list[int]]:
    """Each robot's goals in order, from the cover DP's picks and the chain table."""
    routes: list[list[int]] = [[] for _ in p.starts]
    y = full
    for i in range(len(p.starts) - 1, -1, -1):
        x = int(picks[i][y])
        y ^= x
        e, r = p.starts[i], []
        while x:
            h = int(arg[e, x])
            r.append(h)
            e = p.E[e][h]
            x ^= 1 << h
        routes[i] = r
    return routes


def solve(p: Problem, budget: int = BUDGET) -> list[list[int]]:
    """Every robot's route (goal indices of `p`): exact for at most EXACT_GOALS goals,
    else the local search; goals entered on the way placed canonically (`canonical`)."""
    if not p.goals:
        return [[] for _ in p.starts]
    if len(p.goals) <= EXACT_GOALS:
        return canonical(p, exact(p))
    return canonical(p, _Search(p, budget).run())


def canonical(p: Problem, routes: list[list[int]]) -> list[list[int]]:
    """The same route weights, every goal that a route enters on the way anyway (removing
    it leaves that route's weight as it is) placed where it is first entered: on the route
    and at the place where inserting it costs nothing and it is entered earliest (ties:
    lower robot, then earlier place). Which robot "owns" a sector it drives through is
    then a function of the paths, not of the search's history."""
    routes = [list(r) for r in routes]
    base = [_chain(p, s, r) for s, r in zip(p.starts, routes)]
    for g in range(len(p.goals)):
        a = next(i for i, r in enumerate(routes) if g in r)
        rest = [x for x in routes[a] if x != g]
        if _chain(p, p.starts[a], rest) != base[a]:
            continue
        best = None
        for b, rb in enumerate(routes):
            rb = rest if b == a else rb
            s, w = p.starts[b], 0
            for q in range(len(rb) + 1):
                nb = rb[:q] + [g] + rb[q:]
                if _chain(p, p.starts[b], nb) == base[b]:
                    key = (w + p.W[s][g], b, q)
                    if best is None or key < best[0]:
                        best = (key, nb)
                if q < len(rb):
                    w += p.W[s][rb[q]]
                    s = p.E[s][rb[q]]
        (_, b, _), nb = best
        routes[a] = rest
        routes[b] = nb
    return routes


def route_weights(p: Problem, routes) -> list[int]:
    """Each route's weight (HOPS * nano-metres + operators)."""
    return [_chain(p, s, r) for s, r in zip(p.starts, routes)]


def essential(p: Problem, routes) -> list[list[int]]:
    """Each route without the goals it enters on the way anyway (removing them leaves the
    route's weight as it is): the sectors the robot drives to, in order, vertex indices.
    Two plans with the same essential routes drive the same paths."""
    out = []
    for s0, r in zip(p.starts, routes):
        r = list(r)
        full = _chain(p, s0, r)
        k = 0
        while k < len(r):
            t = r[:k] + r[k + 1:]
            if _chain(p, s0, t) == full:
                r = t
            else:
                k += 1
        out.append([p.goals[g] for g in r])
    return out


def _chain(p: Problem, s: int, route) -> int:
    w = 0
    for g in route:
        w += p.W[s][g]
        s = p.E[s][g]
    return w


def committed(p: Problem, ctx: Context) -> list[list[int]] | None:
    """The routes the stage's members carry (`Member.route`: the routes of the stage before,
    on a stage that brings no new visit, belief or membership), in `p`'s goal indices, when
    they still cover `p`: every goal on exactly one route, every route drivable from its
    robot's state. Else None (no member carries one, or they do not fit: solve afresh)."""
    carried = [x.route for x in ctx.stage.members]
    if not any(carried):
        return None
    index = {ctx.model.ids[g]: k for k, g in enumerate(p.goals)}
    if any(v not in index for r in carried for v in r):
        return None
    routes = [[index[v] for v in r] for r in carried]
    if sorted(g for r in routes for g in r) != list(range(len(p.goals))):
        return None
    for s, r in zip(p.starts, routes):
        for g in r:
            if p.W[s][g] >= _FAR:
                return None
            s = p.E[s][g]
    return routes


def routes_of(ctx: Context, budget: int = BUDGET) -> tuple[Problem, list[list[int]], list]:
    """The stage's problem, every robot's route and its Reach (first operators): the routes
    the members carry when they still fit (`committed`: robots keep their routes while a
    stage changes nothing but where they are), else a fresh solution."""
    p, reaches = build(ctx)
    kept = committed(p, ctx)
    return p, (solve(p, budget) if kept is None else kept), reaches


def plan_route(ctx: Context) -> Choice:
    p, routes, reaches = routes_of(ctx)
    acts: list[Action] = []
    for i, (r, route) in enumerate(zip(reaches, routes)):
        a = doing(ctx, i)  # an operator in progress is finished first
        if a is None:
            a = next((r.action[p.goals[g]] for g in route if r.action[p.goals[g]] is not None),
                     None)
        acts.append(WAIT if a is None else a)
    span = max(route_weights(p, routes), default=0)
    return Choice(tuple(acts), span // HOPS, all(a.is_wait for a in acts),
                  tuple(tuple(p.goals[g] for g in r) for r in routes))
