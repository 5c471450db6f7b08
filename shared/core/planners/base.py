"""The planner interface: what every planner is given, what it returns, and the Plan.

A planner is a pure function `Context -> Choice` (no I/O, no clock, no global random):
`Planner.plan` (shared.core.planners.replica) builds the `Context` of a stage input once,
calls the planner the input's `planner` field names (shared.core.planners.registry), and
applies the common stall breaker and digests to every planner's `Choice` alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from shared.core.actions import WAIT, Action
from shared.core.game import StageGame
from shared.core.model import Model
from shared.core.stage import StageInput

__all__ = ["OK", "STALL", "DONE", "UNREACHABLE", "PlanError", "Context", "Choice", "Plan",
           "PlannerFn", "step_toward"]

OK, STALL, DONE, UNREACHABLE = "ok", "stall", "done", "unreachable"


class PlanError(Exception):
    """A stage input that does not fit the planner's world (wrong world, unknown vertex)."""


@dataclass(frozen=True, slots=True)
class Context:
    """One stage as every planner sees it; built once per stage by `Planner.plan`."""

    stage: StageInput
    model: Model  # the model under the stage's door beliefs
    game: StageGame  # the paper's stage game of this stage (eqs. 7-11)
    verts: tuple[int, ...]  # each member's vertex index, in member order
    unexplored: frozenset[int]  # goal sectors not yet visited (vertex indices)
    solver: str  # the team game's solver ("exact" | "brute")
    horizon: int  # lookahead-H's H; 0 for planners without a horizon


@dataclass(frozen=True, slots=True)
class Choice:
    """A planner's answer: the joint action in member order, its cost, and whether the
    planner found nothing to do (the stall breaker then moves one robot)."""

    actions: tuple[Action, ...]
    cost: int | None  # the planner's own objective where it has one, else the paper's I
    stall: bool
    # `route`: each member's route, its goal sectors in order (vertex indices); () otherwise
    routes: tuple[tuple[int, ...], ...] = ()


PlannerFn = Callable[[Context], Choice]


@dataclass(frozen=True, slots=True)
class Plan:
    """The joint action of one stage, in member order, with its digests."""

    stage: StageInput
    robots: tuple[int, ...]
    actions: tuple[Action, ...]
    labels: tuple[str, ...]
    cost: int | None
    status: str
    unreachable: tuple[str, ...]
    solution_digest: str
    routes: tuple[tuple[str, ...], ...] = ()  # per member, as Choice.routes (sector ids)

    def action_of(self, robot: int) -> Action:
        return self.actions[self.robots.index(robot)]


def step_toward(m: Model, v: int, u: int) -> Action:
    """The first operator of the min-cost path from vertex v to vertex u (Wait if none)."""
    step = m.first_step(v, u)
    if step is None:
        return WAIT
    return next(a for a in m.actions(v) if a.target == step)
