"""A planner replica's whole job: stage input in, joint action out (pure, deterministic).

`plan` builds the stage game from a `StageInput`, solves it (team game: exact or brute
force; selfish game: best-response dynamics), applies the stall breaker when the
optimum is all-Wait while reachable goal sectors remain, and binds the answer to the
input by digests. The stage input's `planner` field selects the planner: "game" (the
paper's, above) or one of the others in `shared.planners` (the same preamble, the same
stall breaker, the same digests). Every replica that runs `plan` on the same input returns the same
`Plan`, bit for bit.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from shared.actions import WAIT, Action
from shared.game import StageGame
from shared.model import INF, Model
from shared.solvers import SOLVERS, solve_selfish
from shared.stage import StageInput, solution_digest, world_digest
from shared.world import World

__all__ = ["Plan", "Planner", "PlanError", "OK", "STALL", "DONE", "UNREACHABLE"]

OK, STALL, DONE, UNREACHABLE = "ok", "stall", "done", "unreachable"


class PlanError(Exception):
    """A stage input that does not fit the planner's world (wrong world, unknown vertex)."""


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

    def action_of(self, robot: int) -> Action:
        return self.actions[self.robots.index(robot)]

    def label_of(self, robot: int) -> str:
        return self.labels[self.robots.index(robot)]


class Planner:
    """Plans stages of one world; keeps one `Model` per set of door beliefs."""

    def __init__(self, world: World, solver: str = "exact", cache: int = 8):
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; use one of {sorted(SOLVERS)}")
        self.world = world
        self.digest = world_digest(world)
        self.solver = solver
        self._models: OrderedDict[tuple, Model] = OrderedDict()
        self._cache = cache

    def model(self, beliefs: tuple[tuple[str, int], ...] = ()) -> Model:
        """The model under these beliefs (the world's own when empty)."""
        key = tuple(beliefs)
        m = self._models.get(key)
        if m is None:
            m = Model(self.world, {d: p / 1_000_000 for d, p in beliefs})
            self._models[key] = m
            if len(self._models) > self._cache:
                self._models.popitem(last=False)
        else:
            self._models.move_to_end(key)
        return m

    def game(self, stage: StageInput) -> tuple[Model, StageGame | None, frozenset[int]]:
        if stage.world != self.digest:
            raise PlanError(f"stage {stage.stage} is for world {stage.world[:12]}, "
                            f"this planner's world is {self.digest[:12]}")
        m = self.model(stage.beliefs)
        try:
            verts = [m.index[x.vertex] for x in stage.members]
            visited = {m.index[v] for v in stage.visited}
            goal = {m.index[v] for v in stage.goal}
        except KeyError as e:
            raise PlanError(f"stage {stage.stage} names unknown vertex {e.args[0]!r}") from None
        unexplored = frozenset(goal - visited)
        if not stage.members:
            return m, None, unexplored
        return m, StageGame(m, verts, [x.position for x in stage.members], unexplored,
                            stage.energy), unexplored

    def plan(self, stage: StageInput) -> Plan:
        m, game, unexplored = self.game(stage)
        robots = tuple(x.robot for x in stage.members)
        verts = [m.index[x.vertex] for x in stage.members]
        reachable = bool(unexplored) and bool(
            (m.dist[np.ix_(verts, sorted(unexplored))] != INF).any())
        if not reachable or game is None:
            status = DONE if not unexplored else UNREACHABLE
            acts = tuple(WAIT for _ in robots)
            names = tuple(m.ids[u] for u in sorted(unexplored))
            return self._result(stage, m, verts, robots, acts, None, status, names)
        if stage.planner != "game":
            from shared.planners import plan_other

            acts, cost, status = plan_other(self, stage, m, game, verts, unexplored)
            if status == STALL:
                acts, cost = self._stall_break(m, verts, unexplored), None
            return self._result(stage, m, verts, robots, acts, cost, status, ())
        if stage.game == "selfish":
            prof = solve_selfish(game)
        elif stage.game == "team":
            prof = SOLVERS[self.solver](game)
        else:
            raise PlanError(f"unknown game {stage.game!r}")
        acts = game.actions(prof)
        cost = game.team_cost(prof)
        status = OK
        if game.all_wait(prof) and not game.claims(prof):
            acts = self._stall_break(m, verts, unexplored)
            cost = None
            status = STALL
        return self._result(stage, m, verts, robots, acts, cost, status, ())

    def _stall_break(self, m: Model, verts: list[int], unexplored: frozenset[int]) -> tuple[Action, ...]:
        """The robot nearest an unexplored goal sector takes the first step of its path."""
        dmin = m.dmin(unexplored)
        best = min((int(dmin[v]), i) for i, v in enumerate(verts) if dmin[v] not in (INF, 0))
        i = best[1]
        v = verts[i]
        u = min(x for x in unexplored if m.dist[v, x] == best[0])
        step = m.first_step(v, u)
        act = next(a for a in m.actions(v) if a.target == step)
        return tuple(act if k == i else WAIT for k in range(len(verts)))

    def _result(self, stage, m, verts, robots, acts, cost, status, unreachable) -> Plan:
        labels = tuple(m.label(v, a) for v, a in zip(verts, acts))
        return Plan(stage, robots, acts, labels, cost, status, unreachable,
                    solution_digest(stage.digest(), robots, labels))
