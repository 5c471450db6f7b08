"""Baseline planners of Burgard et al. (2005): uncoordinated and coordinated greedy.

Both work on the eq. (2) min-cost table of the model (integer nano-units) and send each
robot along the first operator of its min-cost path to the goal sector it picked. Ties
go to the lower vertex index, robots are taken in id order: the result is a function of
the stage input only.
"""

from __future__ import annotations

import numpy as np

from shared.core.actions import WAIT, Action
from shared.core.game import StageGame
from shared.core.model import INF, Model
from shared.core.planners.base import Choice, Context, step_toward
from shared.core.quant import q

__all__ = ["uncoordinated", "greedy", "team_cost_of", "plan_uncoordinated", "plan_greedy"]

_BIG = np.iinfo(np.int64).max // 4


def _table(m: Model, verts: list[int], unexplored: frozenset[int]) -> tuple[list[int], np.ndarray]:
    cols = sorted(unexplored)
    d = m.dist_array[np.ix_(list(verts), cols)]
    d = np.where(d == INF, _BIG, d)
    return cols, d


def uncoordinated(m: Model, verts: list[int], unexplored: frozenset[int]) -> list[Action]:
    """Each robot heads for its own nearest unexplored goal sector, ignoring the others."""
    cols, d = _table(m, verts, unexplored)
    out = []
    for i, v in enumerate(verts):
        k = int(np.argmin(d[i]))  # first minimum: lowest vertex index on ties
        out.append(WAIT if d[i, k] >= _BIG else step_toward(m, v, cols[k]))
    return out


def greedy(m: Model, verts: list[int], unexplored: frozenset[int]) -> list[Action]:
    """Coordinated greedy assignment (Burgard et al. 2005, Alg. 1) on the sector graph.

    Every unexplored goal sector t has utility U_t = R (the game's reward); robot i's cost
    of t is its min-cost path D(x_i, t) (same units, beta = 1). Repeatedly the unassigned
    robot and sector with the largest U_t - D(x_i, t) are paired (lowest robot, then lowest
    sector on ties) and U_t is lowered by R, so a second robot goes there only when every
    other sector is more than R further away. Robots from which nothing is reachable wait.
    """
    cols, d = _table(m, verts, unexplored)
    R = q(m.world.params.reward)
    util = np.full(len(cols), R, dtype=np.int64)
    free = [i for i in range(len(verts)) if (d[i] < _BIG).any()]
    target: dict[int, int] = {}
    while free:
        best = None
        for i in free:
            gain = np.where(d[i] < _BIG, util - d[i], -_BIG)
            k = int(np.argmax(gain))  # first maximum: lowest sector index on ties
            if best is None or gain[k] > best[0]:
                best = (int(gain[k]), i, k)
        _, i, k = best
        target[i] = k
        util[k] -= R
        free.remove(i)
    return [step_toward(m, v, cols[target[i]]) if i in target else WAIT
            for i, v in enumerate(verts)]


def team_cost_of(game: StageGame, acts: list[Action]) -> int | None:
    """The paper's team cost I of a joint action (None if an action is not in A_i)."""
    prof = []
    for row, a in zip(game.options, acts):
        k = next((j for j, o in enumerate(row) if o.action == a), None)
        if k is None:
            return None
        prof.append(k)
    return game.team_cost(tuple(prof))


def plan_uncoordinated(ctx: Context) -> Choice:
    acts = tuple(uncoordinated(ctx.model, list(ctx.verts), ctx.unexplored))
    return Choice(acts, team_cost_of(ctx.game, list(acts)), all(a.is_wait for a in acts))


def plan_greedy(ctx: Context) -> Choice:
    acts = tuple(greedy(ctx.model, list(ctx.verts), ctx.unexplored))
    return Choice(acts, team_cost_of(ctx.game, list(acts)), all(a.is_wait for a in acts))
