"""The logical simulator: plays stages of a world until every goal sector is visited.

Two readings of a stage:
- `sync`: every robot's chosen action runs to completion within the stage (Table 1's rows).
- `event`: the paper's algorithm. All robots drive their straight paths at the same
  speed; the stage ends when the first robot finishes (several if they finish at the same
  instant, compared in nano-metres); the others replan from where they are. A robot
  whose new action equals its current one carries on, counted once in its sequence.

Positions are quantised into each stage input exactly as the coordinator does, so a
logical run and a replica see the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared.actions import Action
from shared.planner import DONE, UNREACHABLE, Planner
from shared.quant import as_cost, q
from shared.stage import Member, StageInput
from shared.world import Point, World

__all__ = ["StageRecord", "Run", "simulate", "MODES", "carried_once"]

MODES = ("sync", "event")
COMPLETE, STAGE_CAP = "complete", "stage-cap"


def carried_once(robots, stages) -> dict[int, list[str]]:
    """Each robot's labels over stages that have `labels` and `carried` (per robot, in
    `robots` order), an action carried on into the next stage counted once."""
    out: dict[int, list[str]] = {r: [] for r in robots}
    for st in stages:
        for r, lab, car in zip(robots, st.labels, st.carried):
            if not car:
                out[r].append(lab)
    return out


@dataclass(frozen=True, slots=True)
class StageRecord:
    """One stage as played: where the robots were, what they did, what it cost."""

    n: int
    vertices: tuple[str, ...]
    positions: tuple[Point, ...]
    labels: tuple[str, ...]
    carried: tuple[bool, ...]
    cost: float | None
    status: str
    finishers: tuple[int, ...]
    visited: tuple[str, ...]
    time: float


@dataclass
class Run:
    """A whole logical run."""

    world: str
    mode: str
    robots: tuple[int, ...]
    stages: list[StageRecord] = field(default_factory=list)
    status: str = ""
    unreachable: tuple[str, ...] = ()
    visited: tuple[str, ...] = ()
    makespan: float = 0.0
    distance: dict[int, float] = field(default_factory=dict)
    energy: dict[int, float] = field(default_factory=dict)
    entries: dict[int, list[str]] = field(default_factory=dict)

    def sequences(self) -> dict[int, list[str]]:
        """Each robot's operators in order, an action carried on counted once."""
        return carried_once(self.robots, self.stages)

    @property
    def redundant_entries(self) -> int:
        """Entries into goal sectors that were already visited."""
        return sum(len(v) for v in self.entries.values())


def simulate(world: World, mode: str = "sync", planner: Planner | str | None = None,
             robots: tuple[int, ...] | None = None, game: str = "team",
             energy: str = "physical", max_stages: int | None = None,
             starts: dict[int, tuple[str, Point]] | None = None,
             name: str | None = None) -> Run:
    """Play the exploration of `world` to its end; see the module docstring.

    `planner` is a `Planner` (it plans the stages' `planner` field, "game"), a planner
    name from `shared.planners.PLANNERS` (every stage input carries it, in its canonical
    spelling), or None for the game planner with the exact solver. `name` gives the
    planner name with a `Planner` object (e.g. one with another solver).
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; use one of {MODES}")
    kind = "game"
    if name is not None:
        from shared.planners import canonical

        kind = canonical(name)
    if isinstance(planner, str):
        from shared.planners import canonical

        kind, planner = canonical(planner), None
    planner = planner or Planner(world)
    m = planner.model()
    first = StageInput.initial(world, robots=robots, game=game, energy=energy, planner=kind)
    if starts:
        members = tuple(Member.at(r, s, p) for r, (s, p) in sorted(starts.items()))
        order = [s.id for s in world.sectors]
        visited = tuple(sorted({s for s, _ in starts.values()} & set(world.goal), key=order.index))
        first = StageInput(first.team, 0, 1, first.world, members, visited, first.goal,
                           first.beliefs, game, energy, kind)
    ids = tuple(x.robot for x in first.members)
    verts = [m.index[x.vertex] for x in first.members]
    pos = [x.position for x in first.members]
    visited = {m.index[v] for v in first.visited}
    goal = set(m.goal)
    current: list[Action | None] = [None] * len(ids)
    run = Run(world.name, mode, ids, distance={r: 0.0 for r in ids}, energy={r: 0.0 for r in ids},
              entries={r: [] for r in ids})
    cap = max_stages or 4 * m.n * max(1, len(ids)) + 10
    clock = 0.0
    for n in range(1, cap + 1):
        stage = StageInput(first.team, 0, n, first.world,
                           tuple(Member.at(r, m.ids[v], p) for r, v, p in zip(ids, verts, pos)),
                           tuple(m.ids[v] for v in sorted(visited)), first.goal, first.beliefs,
                           game, energy, kind)
        pos = [x.position for x in stage.members]
        plan = planner.plan(stage)
        if plan.status in (DONE, UNREACHABLE):
            run.status = COMPLETE if plan.status == DONE else UNREACHABLE
            run.unreachable = plan.unreachable
            break
        acts = plan.actions
        carried = tuple(mode == "event" and a == c for a, c in zip(acts, current))
        ends = [m.end_point(v, a, p) for v, a, p in zip(verts, acts, pos)]
        lengths = [math.hypot(e[0] - p[0], e[1] - p[1]) for e, p in zip(ends, pos)]
        movers = [i for i, a in enumerate(acts) if not a.is_wait]
        if mode == "sync":
            finishers = movers
            dt = max((lengths[i] for i in movers), default=0.0)
        else:
            shortest = min(q(lengths[i]) for i in movers)
            finishers = [i for i in movers if q(lengths[i]) == shortest]
            dt = lengths[finishers[0]]
        before = tuple(m.ids[v] for v in verts)
        for i in movers:
            a, p, e = acts[i], pos[i], ends[i]
            if i in finishers:
                step, newp = lengths[i], e
            else:
                f = dt / lengths[i]
                step, newp = dt, Point(p[0] + (e[0] - p[0]) * f, p[1] + (e[1] - p[1]) * f)
            factor = 0.0 if energy == "graph" else m.edges[(verts[i], a.target)].factor
            run.distance[ids[i]] += step
            run.energy[ids[i]] += step * factor
            pos[i] = newp
            if i in finishers:
                if energy == "graph":
                    run.energy[ids[i]] += as_cost(m.edges[(verts[i], a.target)].weight)
                verts[i] = a.target
        for i in finishers:
            v = verts[i]
            if v in goal and not m.is_door(v):
                if v in visited:
                    run.entries[ids[i]].append(m.ids[v])
                visited.add(v)
        for i, a in enumerate(acts):
            current[i] = None if i in finishers else a
        clock += dt
        run.stages.append(StageRecord(
            n, before, tuple(stage.members[i].position for i in range(len(ids))), plan.labels,
            carried, None if plan.cost is None else as_cost(plan.cost), plan.status,
            tuple(ids[i] for i in finishers), tuple(m.ids[v] for v in sorted(visited)), clock))
    else:
        run.status = STAGE_CAP
    run.visited = tuple(m.ids[v] for v in sorted(visited))
    run.makespan = clock
    return run
