"""A planner replica's whole job: stage input in, joint action out (pure, deterministic).

`Planner.plan` checks the stage input against its world, detects "done" and
"unreachable", builds the stage's `Context` once, calls the planner the input's `planner`
field names (shared.core.planners.registry: the paper's game or another), applies the
stall breaker when that planner found nothing to do while reachable goal sectors remain,
and binds the answer to the input by digests. Every replica that runs `plan` on the same
input returns the same `Plan`, bit for bit.
"""

from __future__ import annotations

from collections import OrderedDict

from shared.core.actions import WAIT, Action
from shared.core.contention import edge_failures, share_doors
from shared.core.game import StageGame
from shared.core.model import INF, Model
from shared.core.planners.base import DONE, OK, STALL, UNREACHABLE, Context, Plan, PlanError
from shared.core.planners.registry import resolve
from shared.core.solvers import SOLVERS
from shared.core.stage import StageInput, solution_digest, world_digest
from shared.core.world import World

__all__ = ["Planner"]


class Planner:
    """Plans stages of one world; keeps one `Model` per set of door beliefs.

    bodies: the robots are bodies that cannot share a door disc (the agents' replicas);
    then a door wanted by two robots in a stage is given to one at a time
    (`shared.core.contention.share_doors`). Off for the logical simulator, whose robots
    are the paper's points. The same stage input gives the same plan in every replica
    of the same kind.
    """

    def __init__(self, world: World, solver: str = "exact", cache: int = 8, *,
                 bodies: bool = False):
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; use one of {sorted(SOLVERS)}")
        self.world = world
        self.digest = world_digest(world)
        self.solver = solver
        self.bodies = bodies
        self._models: OrderedDict[tuple, Model] = OrderedDict()
        self._cache = cache
        self._last: tuple[StageInput, Model] | None = None

    def model(self, beliefs: tuple[tuple[str, int], ...] = (),
              failures: tuple[tuple[str, str, int], ...] = ()) -> Model:
        """The model under these beliefs (the world's own when empty) and edge failures."""
        key = (tuple(beliefs), tuple(failures))
        m = self._models.get(key)
        if m is None:
            m = Model(self.world, {d: p / 1_000_000 for d, p in beliefs},
                      failures={(a, b): c for a, b, c in failures})
            self._models[key] = m
            if len(self._models) > self._cache:
                self._models.popitem(last=False)
        else:
            self._models.move_to_end(key)
        return m

    def model_for(self, stage: StageInput) -> Model:
        """The model a stage is planned in: its beliefs, bodies and learned failures
        (the last stage's is kept: an agent asks for it again after planning)."""
        last = self._last
        if last is not None and last[0] is stage:
            return last[1]
        m = self.model(stage.beliefs, edge_failures(self.world, stage, self.model()))
        self._last = (stage, m)
        return m

    def game(self, stage: StageInput) -> tuple[Model, StageGame | None, frozenset[int]]:
        if stage.world != self.digest:
            raise PlanError(f"stage {stage.stage} is for world {stage.world[:12]}, "
                            f"this planner's world is {self.digest[:12]}")
        m = self.model_for(stage)
        try:
            verts = [m.index[x.vertex] for x in stage.members]
            visited = {m.index[v] for v in stage.visited}
            goal = {m.index[v] for v in stage.goal}
        except KeyError as e:
            raise PlanError(f"stage {stage.stage} names unknown vertex {e.args[0]!r}") from None
        unexplored = frozenset(goal - visited)
        if not stage.members:
            return m, None, unexplored
        try:
            banned = [m.index[x.came_from] if x.came_from else -1 for x in stage.members]
        except KeyError as e:
            raise PlanError(f"stage {stage.stage} names unknown vertex {e.args[0]!r}") from None
        return m, StageGame(m, verts, [x.position for x in stage.members], unexplored,
                            stage.energy, banned=banned), unexplored

    def plan(self, stage: StageInput) -> Plan:
        m, game, unexplored = self.game(stage)
        robots = tuple(x.robot for x in stage.members)
        verts = tuple(m.index[x.vertex] for x in stage.members)
        reachable = any(m.dist[v, u] != INF for v in verts for u in unexplored)
        if not reachable or game is None:
            status = DONE if not unexplored else UNREACHABLE
            acts = tuple(WAIT for _ in robots)
            names = tuple(m.ids[u] for u in sorted(unexplored))
            return self._result(stage, m, verts, robots, acts, None, status, names)
        try:
            fn, horizon = resolve(stage.planner)
        except ValueError as e:
            raise PlanError(str(e)) from None
        choice = fn(Context(stage, m, game, verts, unexplored, self.solver, horizon))
        acts, cost, status = choice.actions, choice.cost, OK
        routes = tuple(tuple(m.ids[g] for g in r) for r in choice.routes)
        if choice.stall:
            acts, cost, status = self._stall_break(m, verts, unexplored), None, STALL
            routes = ()
        shared = share_doors(m, stage, verts, acts) if self.bodies else acts
        if shared != acts:  # bodies would meet in a door: not the paper's cost any more
            acts, cost = shared, None
        return self._result(stage, m, verts, robots, acts, cost, status, (), routes)

    def _stall_break(self, m: Model, verts, unexplored: frozenset[int]) -> tuple[Action, ...]:
        """The robot nearest an unexplored goal sector takes the first step of its path."""
        dmin = m.dmin(unexplored, verts)
        best = min((d, i) for i, d in enumerate(dmin) if d not in (INF, 0))
        i = best[1]
        v = verts[i]
        u = min(x for x in unexplored if m.dist[v, x] == best[0])
        step = m.first_step(v, u)
        act = next(a for a in m.actions(v) if a.target == step)
        return tuple(act if k == i else WAIT for k in range(len(verts)))

    def _result(self, stage, m, verts, robots, acts, cost, status, unreachable,
                routes=()) -> Plan:
        labels = tuple(m.label(v, a) for v, a in zip(verts, acts))
        return Plan(stage, robots, acts, labels, cost, status, unreachable,
                    solution_digest(stage.digest(), robots, labels), routes)
