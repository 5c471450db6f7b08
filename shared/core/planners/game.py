"""The paper's planner: the stage's team game (eq. 13) or its selfish variant."""

from __future__ import annotations

from shared.core.planners.base import Choice, Context, PlanError
from shared.core.solvers import SOLVERS, solve_selfish

__all__ = ["plan"]


def plan(ctx: Context) -> Choice:
    """The team-cost minimum (a Nash equilibrium, eq. 12) or a selfish equilibrium.

    It asks for the stall breaker when every robot waits and none claims a sector.
    """
    game = ctx.game
    if ctx.stage.game == "selfish":
        prof = solve_selfish(game)
    elif ctx.stage.game == "team":
        prof = SOLVERS[ctx.solver](game)
    else:
        raise PlanError(f"unknown game {ctx.stage.game!r}")
    return Choice(game.actions(prof), game.team_cost(prof),
                  game.all_wait(prof) and not game.claims(prof))
