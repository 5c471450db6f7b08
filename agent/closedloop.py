"""An in-process closed loop without Zenoh: a physics world, one `Controller` per robot
and the planner, staged the way the coordinator and the agents do it.

Every control tick (20 Hz of simulated time) each robot is localised with hysteresis
(`Model.localise`), the visited set grows by the goal sectors the robots are in, and
each controller is stepped. A new stage starts at the first of: a robot's action is
done, it failed, or its vertex changed to anything but its target. The stage input is
built from the poses of that tick (`Member.at`, quantised like the coordinator's), every
robot plans it, and a robot whose new action equals its current one (same operator,
same target, same vertex, not ended) carries on. A failure naming a door drops its
belief (o / 4, 0 below 0.01), as the coordinator does. The physics object only needs
`dt`, `command`, `step`, `pose` and `ranges` (e.g. `worldsim.physics.PhysicsWorld`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

from agent.controller import DONE, FAILED, Controller
from shared.core.actions import WAIT, Action
from shared.core.logsim import carried_once
from shared.core.planners import DONE as PLAN_DONE, UNREACHABLE, Planner
from shared.core.quant import qprob, unqprob
from shared.core.stage import Member, StageInput
from shared.core.world import World

__all__ = ["Physics", "StageLog", "TeamRun", "run_team"]

_BELIEF_FACTOR, _BELIEF_FLOOR = 4.0, 0.01


class Physics(Protocol):
    dt: float

    def command(self, rid: int, vel: float, omega: float) -> None: ...
    def step(self) -> None: ...
    def pose(self, rid: int) -> tuple[float, float, float]: ...
    def ranges(self, rid: int) -> Sequence[float]: ...


@dataclass(frozen=True, slots=True)
class StageLog:
    """One stage: when it started, why, and each robot's label (carried or new)."""

    n: int
    t: float
    reason: str
    labels: tuple[str, ...]
    carried: tuple[bool, ...]


@dataclass
class TeamRun:
    """What a closed-loop run did."""

    robots: tuple[int, ...]
    stages: list[StageLog] = field(default_factory=list)
    vertices: dict[int, list[str]] = field(default_factory=dict)
    trace: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    failures: list[tuple[float, int, str, str]] = field(default_factory=list)
    status: str = ""
    time: float = 0.0
    visited: tuple[str, ...] = ()

    def sequences(self) -> dict[int, list[str]]:
        """Each robot's operators in order, an action carried on counted once."""
        return carried_once(self.robots, self.stages)


def run_team(world: World, physics: Physics, robots: Sequence[int], t_max: float = 120.0,
             control_dt: float = 0.05, planner: Planner | None = None,
             max_speed: float = 0.5, progress_timeout: float = 8.0,
             team: str = "closedloop") -> TeamRun:
    """Explore `world` with the robots already added to `physics`; see the module doc."""
    planner = planner or Planner(world)
    geo = planner.model()
    ids = tuple(sorted(robots))
    substeps = max(1, round(control_dt / physics.dt))
    ctl = {r: Controller(geo, max_speed=max_speed, progress_timeout=progress_timeout)
           for r in ids}
    first = StageInput.initial(world, team=team, robots=ids)
    beliefs = dict(first.beliefs)
    order = [s.id for s in world.sectors]
    goal = set(world.goal)
    verts: dict[int, int] = {r: geo.localise(physics.pose(r)[:2]) for r in ids}
    visited = {geo.ids[v] for v in verts.values()} & goal
    held: dict[int, tuple[int, Action]] = {r: (verts[r], WAIT) for r in ids}
    ended: dict[int, bool] = {r: True for r in ids}
    run = TeamRun(ids, vertices={r: [geo.ids[verts[r]]] for r in ids}, trace={r: [] for r in ids})
    n = 0
    t = 0.0

    def new_stage(reason: str) -> bool:
        nonlocal n
        n += 1
        members = tuple(Member.at(r, geo.ids[verts[r]], physics.pose(r)[:2]) for r in ids)
        stage = StageInput(team, 0, n, first.world, members,
                           tuple(sorted(visited, key=order.index)), first.goal,
                           tuple(sorted(beliefs.items(), key=lambda b: [d.id for d in world.doors].index(b[0]))),
                           first.game, first.energy)
        plan = planner.plan(stage)
        if plan.status in (PLAN_DONE, UNREACHABLE):
            run.status = "complete" if plan.status == PLAN_DONE else "unreachable"
            return False
        labels, carried = [], []
        for r in ids:
            a = plan.action_of(r)
            v = verts[r]
            same = held[r] == (v, a) and not ended[r]
            if not same:
                ctl[r].set_operator(v, a, physics.pose(r), t)
                held[r] = (v, a)
                ended[r] = False
            labels.append(geo.label(v, a))
            carried.append(same)
        run.stages.append(StageLog(n, t, reason, tuple(labels), tuple(carried)))
        return True

    if not new_stage("start"):
        return run
    while t < t_max:
        poses = {r: physics.pose(r) for r in ids}
        reason = ""
        cmds = {}
        for r in ids:
            v = geo.localise(poses[r][:2], verts[r])
            if v is None:
                v = verts[r]
            if v != verts[r]:
                run.vertices[r].append(geo.ids[v])
            prev, verts[r] = verts[r], v
            if geo.ids[v] in goal and not geo.is_door(v):
                visited.add(geo.ids[v])
            run.trace[r].append((t, poses[r][0], poses[r][1]))
            cmd = cmds[r] = ctl[r].step(t, poses[r], physics.ranges(r), v)
            if ended[r]:
                continue
            if cmd.state == DONE:
                ended[r], reason = True, reason or "done"
            elif cmd.state == FAILED:
                ended[r], reason = True, reason or "failed"
                run.failures.append((t, r, cmd.reason, cmd.door))
                if cmd.door in beliefs:
                    o = unqprob(beliefs[cmd.door]) / _BELIEF_FACTOR
                    beliefs[cmd.door] = 0 if o < _BELIEF_FLOOR else qprob(o)
            elif v != prev and v != geo.result(*held[r]):
                reason = reason or "vertex"
        if reason:
            before = {r: held[r] for r in ids}
            if not new_stage(reason):
                break
            for r in ids:  # a robot given a new operator acts on it at this tick
                if not run.stages[-1].carried[ids.index(r)] or before[r] != held[r]:
                    cmds[r] = ctl[r].step(t, poses[r], physics.ranges(r), verts[r])
        for r in ids:
            physics.command(r, cmds[r].vel, cmds[r].omega)
        for _ in range(substeps):
            physics.step()
        t = round(t + control_dt, 9)
    else:
        run.status = run.status or "timeout"
    run.time = t
    run.visited = tuple(sorted(visited, key=order.index))
    return run

