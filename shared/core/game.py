"""One stage of the exploration game: the cost I = -I_R + I_E + I_D (eqs. 7-11).

A `StageGame` fixes, for every robot, its admissible actions (canonical order) and each
action's own cost c_i(a) = E_i(a) + D_min(x_i^{n+1}) in integer nano-units, and which
unexplored goal sector the action enters (it may earn the reward there). The team cost
of a profile is sum_i c_i(a_i) - R * (number of distinct unexplored sectors entered),
which is eq. (7) with R/k shared among the k robots entering one sector (eq. 8).

Comparison rule (see shared.core.quant): profiles are ordered by (team cost, number of
Waits, robot 1's action rank, robot 2's action rank, ...). The minimum of that order
is "the" solution; both solvers return it.

Actions after which no unexplored goal sector is reachable would cost infinity: they
are left out of A_i. A robot from whose vertex none is reachable has only Wait.

Free moves. The paper's preconditions admit GoTo(S1, S2) whenever x_i = S1 and
w(S1, S2) is finite, and every operator likewise; with physical energy a move whose
straight drive has length 0 (the robot already stands where the operator ends, e.g. on
the portal it just crossed) costs I_E = 0. Such a *free* move (quantised I_E = 0) is
admissible only when it enters an unexplored goal sector or strictly lowers the mover's
D_min under this stage's unexplored set. A free move that does neither costs
D_min(x') >= D_min(x) = the cost of Wait and claims nothing, so it is never strictly
better than Wait: leaving it out removes only ties (which the fewest-Waits rule would
otherwise break towards it, so the robot hopped across the same wall forever without
moving) and never changes the stage's minimum cost. `free_moves="all"` keeps every free
move (the paper's preconditions literally, hop included). The termination argument is
in docs/protocol.md.
"""

from __future__ import annotations

from collections import Counter
from typing import NamedTuple, Sequence

from shared.core.actions import W, WAIT, Action
from shared.core.model import INF, Model
from shared.core.quant import q
from shared.core.world import Point

__all__ = ["StageGame", "Option", "Profile", "nash_violations", "GAMES", "FREE_MOVES"]

GAMES = ("team", "selfish")
FREE_MOVES = ("useful", "all")  # which free (zero-energy) moves are admissible; see above
Profile = tuple[int, ...]  # per robot, the index of its action in its option list


class Option(NamedTuple):
    """One admissible action of one robot with its own cost terms."""

    action: Action
    energy: int  # I_E term, nano-units
    dist: int  # D_min of the resulting vertex, nano-units
    claim: int  # the unexplored goal sector entered (vertex index), or -1

    @property
    def cost(self) -> int:
        return self.energy + self.dist

    @property
    def is_wait(self) -> bool:
        return self.action.is_wait


class StageGame:
    """The normal-form game of one stage: robots, their options and the cost rule."""

    def __init__(self, model: Model, vertices: Sequence[int], positions: Sequence[Point],
                 unexplored: frozenset[int], energy: str = "physical",
                 free_moves: str = "useful", banned: Sequence[int] = ()):
        """`banned` (beyond the paper): per robot, a target vertex its moves may not have
        this stage (-1: none), the commitment rule of docs/protocol.md."""
        if free_moves not in FREE_MOVES:
            raise ValueError(f"unknown free_moves {free_moves!r}; use one of {FREE_MOVES}")
        self.model = model
        self.vertices = tuple(vertices)
        self.positions = tuple(positions)
        self.unexplored = unexplored
        self.reward = model.world.params.reward
        self.R = q(self.reward)
        acts_of = model.actions
        results = sorted({v if a.op == W else a.target for v in set(self.vertices)
                          for a in acts_of(v)})  # every x^{n+1} of model.result
        dmin = dict(zip(results, model.dmin(unexplored, results)))
        options: list[tuple[Option, ...]] = []
        bans = tuple(banned) or (-1,) * len(self.vertices)
        useful = free_moves == "useful"
        for v, p, ban in zip(self.vertices, self.positions, bans):
            dv = dmin[v]
            opts = []
            for a, e in zip(acts_of(v), model.energies(v, p, energy)):
                if a.op == W:  # x^{n+1} = v, no energy
                    if dv != INF:
                        opts.append(Option(a, 0, dv, v if v in unexplored else -1))
                    continue
                x1 = a.target
                d = dmin[x1]
                if x1 == ban or d == INF:
                    continue
                claim = x1 if x1 in unexplored else -1
                if e == 0 and useful and claim < 0 and not d < dv:
                    continue  # a free move that neither explores nor gets closer (see above)
                opts.append(Option(a, e, d, claim))
            if not opts:
                opts.append(Option(WAIT, 0, 0, -1))
            options.append(tuple(opts))
        self.options: tuple[tuple[Option, ...], ...] = tuple(options)
        # the same numbers as plain tuples, for the solvers' inner loops
        self.cost_of = tuple(tuple([o.energy + o.dist for o in row]) for row in options)
        self.wait_of = tuple(tuple([1 if o.action.op == W else 0 for o in row]) for row in options)
        self.claim_of = tuple(tuple([o.claim for o in row]) for row in options)

    @property
    def n(self) -> int:
        return len(self.vertices)

    def actions(self, profile: Profile) -> tuple[Action, ...]:
        return tuple(self.options[i][k].action for i, k in enumerate(profile))

    def team_cost(self, profile: Profile) -> int:
        """I(a_1..a_N) = -I_R + I_E + I_D, exact (nano-units)."""
        total = 0
        claimed = set()
        for i, k in enumerate(profile):
            o = self.options[i][k]
            total += o.cost
            if o.claim >= 0:
                claimed.add(o.claim)
        return total - self.R * len(claimed)

    def own_cost(self, i: int, profile: Profile) -> int:
        """Robot i's own terms in the selfish game: E_i + D_min,i - R/k (floor in nano-units)."""
        o = self.options[i][profile[i]]
        if o.claim < 0:
            return o.cost
        k = sum(1 for j, kj in enumerate(profile) if self.options[j][kj].claim == o.claim)
        return o.cost - self.R // k

    def key(self, profile: Profile) -> tuple:
        """The comparison rule's sort key of a team profile."""
        return (self.team_cost(profile), self.waits(profile), profile)

    def waits(self, profile: Profile) -> int:
        return sum(1 for i, k in enumerate(profile) if self.options[i][k].is_wait)

    def all_wait(self, profile: Profile) -> bool:
        return all(self.options[i][k].is_wait for i, k in enumerate(profile))

    def claims(self, profile: Profile) -> Counter:
        return Counter(self.options[i][k].claim for i, k in enumerate(profile)
                       if self.options[i][k].claim >= 0)


def nash_violations(game: StageGame, profile: Profile, kind: str = "team") -> list[tuple[int, int, int]]:
    """Deviations that break the Nash inequalities (12) at `profile`.

    Returns (robot, option index, gain) for every unilateral change that lowers the
    deviating robot's cost (the team cost in the team game, its own in the selfish one).
    An empty list means `profile` is a Nash equilibrium.
    """
    cost = game.team_cost if kind == "team" else None
    out = []
    for i in range(game.n):
        base = cost(profile) if cost else game.own_cost(i, profile)
        for k in range(len(game.options[i])):
            if k == profile[i]:
                continue
            alt = profile[:i] + (k,) + profile[i + 1:]
            c = cost(alt) if cost else game.own_cost(i, alt)
            if c < base:
                out.append((i, k, base - c))
    return out
