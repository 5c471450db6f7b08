"""Time-aware variants of the team game (beyond the paper): `game-time` and `lookahead`.

game-time
    The paper's stage game with one more per-option term: a Wait costs WAIT_PENALTY
    (2 cost units, 1/10 of R) for a robot that has an admissible action towards a
    reachable goal sector. In the paper's cost a move along a min-cost path lowers D_min
    by about what it costs in I_E, so moving and waiting cost nearly the same and robots
    not collecting a reward often wait; the penalty makes waiting the worse choice
    unless moving costs more than 2 units over what it gains (e.g. running after a
    sector another robot collects). The penalty is a per-option cost, so the team optimum
    is still the exact assignment of `solve_exact` (or brute force). Options that take no
    time pay it too: a drive of zero length (FindDoor from inside the door disc, GoTo onto
    the wall the robot stands on, TraverseDoor back to the side it is on) costs the
    penalty plus one nano-unit, else such free hops beat a penalised Wait and the event
    clock stops. Progress rule: a robot's moves that neither enter an unexplored goal
    sector nor lower its own D_min are left out. Between two first entries every stage
    then lowers sum_i D_min(x_i) (some robot finishes a move), so every run ends. 2 units is the
    brief's suggestion, kept: it removed the game's waits (35-65 % of robot-stages) from
    the runs; other values were not swept (benchmarks/README.md).

lookahead (H stages)
    The paper names its one-step horizon as the weakness. lookahead-H minimises the cost
    of H consecutive stages, J = sum_h (I_E,h - R * |sectors first entered at h|) +
    D_min after stage H, each stage's terms weighted 1/2 of the stage before (floor in
    nano-units; without it a reward collected now or one stage later is the same J, and
    robots put entries off one stage after another), where stage h+1 starts with every robot at the end point of its
    stage-h action (the synchronous reading) and the visited set grown by stage h's
    entries; D_min after the last stage is the paper's cost-to-go. With H = 1 J is
    exactly the stage cost I, and the search below returns the game's own answer. For
    H >= 2 every stage of the horizon uses game-time's stage game (the wait penalty and
    the progress rule, which also guarantees that runs end).
    Effort bound: the last stage's minimum is the exact assignment (one
    linear_sum_assignment). At every earlier stage, if the joint action space has at most
    EXACT_JOINT (256) profiles they are all enumerated (exact); otherwise a coordinate
    descent starts at that stage's exact game optimum and changes one robot at a time to
    strictly better profiles, at most SWEEPS (3) sweeps over all robots' actions. So a
    stage costs at most (max(EXACT_JOINT, SWEEPS * sum_i |A_i|))^(H-1) assignments:
    H = 2 is exact up to 256 joint actions (3 robots with 6 actions each) and bounded
    above that. Ties: lowest J, then fewest Waits, then the canonical profile order.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np

from shared.core.actions import Action
from shared.core.game import Option, StageGame
from shared.core.model import Model
from shared.core.planners.base import Choice, Context
from shared.core.quant import q, qpos, unqpos
from shared.core.solvers import SOLVERS, solve_exact
from shared.core.world import Point

__all__ = ["WAIT_PENALTY", "EXACT_JOINT", "SWEEPS", "timed_game", "plan_game_time",
           "plan_lookahead", "Lookahead"]

WAIT_PENALTY = q(2.0)
LOOKAHEAD_PENALTY = WAIT_PENALTY
DISCOUNT = 2  # each later stage of the horizon counts 1/DISCOUNT of the one before
EXACT_JOINT = 256
SWEEPS = 3


def _timed(row: tuple[Option, ...], penalty: int, dcur: int) -> tuple[Option, ...]:
    if len(row) == 1 or penalty == 0:
        return row
    out = []
    for o in row:
        if not (o.is_wait or o.claim >= 0 or o.dist < dcur):
            continue  # the progress rule: no move away from every unexplored sector
        if o.is_wait:
            o = Option(o.action, o.energy + penalty, o.dist, o.claim)
        elif o.energy == 0:  # a drive of zero length takes no time either
            o = Option(o.action, penalty + 1, o.dist, o.claim)
        out.append(o)
    return tuple(out)


def timed_game(game: StageGame, penalty: int = WAIT_PENALTY) -> StageGame:
    """The stage game with `penalty` added to every option of a robot that can move which
    takes no time: its Wait, and zero-length drives (1 nano-unit more than Waiting);
    and without the moves that neither enter an unexplored goal sector nor lower the
    robot's D_min (the progress rule)."""
    g = copy.copy(game)
    dcur = game.model.dmin(game.unexplored, game.vertices)
    g.options = tuple(_timed(row, penalty, d) for row, d in zip(game.options, dcur))
    # the solvers' per-option tuples (built once by StageGame) must follow the options
    g.cost_of = tuple(tuple(o.energy + o.dist for o in row) for row in g.options)
    g.wait_of = tuple(tuple(1 if o.action.is_wait else 0 for o in row) for row in g.options)
    g.claim_of = tuple(tuple(o.claim for o in row) for row in g.options)
    return g


def plan_game_time(ctx: Context) -> Choice:
    g = timed_game(ctx.game)
    prof = SOLVERS[ctx.solver](g)
    return Choice(g.actions(prof), g.team_cost(prof), g.all_wait(prof))


def plan_lookahead(ctx: Context) -> Choice:
    la = Lookahead(ctx.model, ctx.stage.energy, LOOKAHEAD_PENALTY if ctx.horizon > 1 else 0)
    game = timed_game(ctx.game, la.penalty) if la.penalty else ctx.game
    value, prof = la.root(game, ctx.horizon)
    return Choice(game.actions(prof), value, game.all_wait(prof))


def _qp(p: Point) -> Point:
    """A point as the next stage input carries it (micrometres)."""
    return Point(unqpos(qpos(p[0])), unqpos(qpos(p[1])))


class Lookahead:
    """The H-stage search of one planning call (its caches live as long as it does)."""

    def __init__(self, m: Model, energy: str, penalty: int = 0):
        self.penalty = penalty
        self.m = m
        self.energy = energy
        self.R = q(m.world.params.reward)
        self._opts: dict[tuple, tuple[Option, ...]] = {}
        self._next: dict[tuple, tuple[int, Point]] = {}
        self.evaluations = 0
        self.horizon = 1

    def options(self, v: int, p: Point, unexplored: frozenset[int]) -> tuple[Option, ...]:
        key = (v, p, unexplored)
        o = self._opts.get(key)
        if o is None:
            o = StageGame(self.m, [v], [p], unexplored, self.energy).options[0]
            if self.penalty:
                o = _timed(o, self.penalty, self.m.dmin(unexplored, [v])[0])
            self._opts[key] = o
        return o

    def after(self, v: int, p: Point, a: Action) -> tuple[int, Point]:
        key = (v, p, a)
        r = self._next.get(key)
        if r is None:
            r = (self.m.result(v, a), _qp(self.m.end_point(v, a, p)))
            self._next[key] = r
        return r

    def terminal(self, rows: list[tuple[Option, ...]]) -> int:
        """min over joint actions of sum(E + D_min) - R * |distinct sectors entered|."""
        self.evaluations += 1
        claims = sorted({o.claim for row in rows for o in row if o.claim >= 0})
        col = {s: c for c, s in enumerate(claims)}
        n, nc = len(rows), len(claims)
        M = np.full((n, nc + n), np.inf)
        for r, row in enumerate(rows):
            M[r, nc + r] = min(o.cost for o in row)
            for o in row:
                if o.claim >= 0:
                    c = col[o.claim]
                    M[r, c] = min(M[r, c], o.cost - self.R)
        from scipy.optimize import linear_sum_assignment  # here: agents may never need it

        rr, cc = linear_sum_assignment(M)
        total = 0
        for r, c in zip(rr, cc):  # exact integers again
            row = rows[r]
            if c >= nc:
                total += min(o.cost for o in row)
            else:
                total += min(o.cost for o in row if o.claim == claims[c]) - self.R
        return total

    def value(self, states: tuple[tuple[int, Point], ...], unexplored: frozenset[int], h: int) -> int:
        """The minimum of J over the next h stages from `states`."""
        if not unexplored:
            return 0
        rows = [self.options(v, p, unexplored) for v, p in states]
        if h == 1:
            return self.terminal(rows)
        return self._search(states, rows, unexplored, h, None)[0]

    def root(self, game: StageGame, h: int) -> tuple[int, tuple[int, ...]]:
        self.horizon = h
        states = tuple((v, _qp(p)) for v, p in zip(game.vertices, game.positions))
        rows = list(game.options)
        return self._search(states, rows, game.unexplored, h, solve_exact(game))

    def _joint(self, states, rows, unexplored, h, prof) -> int:
        e = 0
        entered = set()
        nxt = []
        for (v, p), row, k in zip(states, rows, prof):
            o = row[k]
            if h == 1:
                e += o.cost
            else:
                e += o.energy
                nxt.append(self.after(v, p, o.action))
            if o.claim >= 0:
                entered.add(o.claim)
        e -= self.R * len(entered)
        if h == 1:
            return e
        return e + self.value(tuple(nxt), unexplored - entered, h - 1) // DISCOUNT

    def _search(self, states, rows, unexplored, h, seed) -> tuple[int, tuple[int, ...]]:

        def key(prof):
            waits = sum(1 for row, k in zip(rows, prof) if row[k].is_wait)
            return (self._joint(states, rows, unexplored, h, prof), waits, prof)

        if math.prod(len(r) for r in rows) <= EXACT_JOINT:
            best = min(key(p) for p in itertools.product(*(range(len(r)) for r in rows)))
            return best[0], best[2]
        if seed is None:
            seed = solve_exact(StageGame(self.m, [v for v, _ in states], [p for _, p in states],
                                         unexplored, self.energy))
        best = key(tuple(seed))
        for _ in range(SWEEPS):
            moved = False
            for i, row in enumerate(rows):
                for k in range(len(row)):
                    if k == best[2][i]:
                        continue
                    alt = key(best[2][:i] + (k,) + best[2][i + 1:])
                    if alt < best:
                        best, moved = alt, True
            if not moved:
                break
        return best[0], best[2]
