"""The logical simulator: plays stages of a world until every goal sector is visited.

Two readings of a stage:
- `sync`: every robot's chosen action runs to completion within the stage (Table 1's rows).
- `event`: the paper's algorithm. All robots drive their straight paths at the same
  speed; the stage ends when the first robot finishes (several if they finish at the same
  instant, compared in nano-metres); the others replan from where they are. A robot
  whose new action equals its current one carries on, counted once in its sequence.

Positions are quantised into each stage input exactly as the coordinator does, so a
logical run and a replica see the same numbers; as the coordinator does, a stage that
brings no new visit carries each member's route of the stage before (`Member.route`, the
`route` planner's), and under `route` every member that did not finish carries the operator
it is in the middle of (`Member.doing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from shared.core.actions import Action
from shared.core.model import Model
from shared.core.planners import DONE, UNREACHABLE, Planner, canonical
from shared.core.quant import as_cost, q, qprob
from shared.core.stage import Member, StageInput
from shared.core.world import Point, World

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
    input: StageInput  # the stage input this stage was planned from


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
             name: str | None = None, beliefs: dict[str, float] | None = None) -> Run:
    """Play the exploration of `world` to its end; see the module docstring.

    `planner` is a `Planner` (it plans the stages' `planner` field, "game"), a planner
    name from `shared.core.planners.PLANNERS` (every stage input carries it, in its canonical
    spelling), or None for the game planner with the exact solver. `name` gives the
    planner name with a `Planner` object (e.g. one with another solver). `beliefs`
    (door id -> open probability) replaces the map's door beliefs in every stage input,
    e.g. 0 for doors the team knows are closed.
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; use one of {MODES}")
    kind = canonical(name) if name is not None else "game"
    if isinstance(planner, str):
        kind, planner = canonical(planner), None
    planner = planner or Planner(world)
    m = planner.model()
    first = _first_stage(world, robots, game, energy, kind, starts)
    if beliefs:
        first = replace(first, beliefs=tuple((d, qprob(beliefs[d]) if d in beliefs else o)
                                             for d, o in first.beliefs))
    st = _State(m, first)
    ids = st.ids
    run = Run(world.name, mode, ids, distance={r: 0.0 for r in ids}, energy={r: 0.0 for r in ids},
              entries={r: [] for r in ids})
    cap = max_stages or 4 * m.n * max(1, len(ids)) + 10
    kept = None  # (visited set, routes) of the stage before, for the next if nothing changes
    for n in range(1, cap + 1):
        visited = tuple(m.ids[v] for v in sorted(st.visited))
        members = st.members()
        if kept is not None and kept[0] == visited:  # nothing new: the routes carry on
            members = tuple(replace(x, route=r) for x, r in zip(members, kept[1]))
        if kind == "route":  # who is in the middle of an operator finishes it first
            members = tuple(replace(x, doing=f"{a.op} {m.ids[a.target]}")
                            if a is not None and not a.is_wait else x
                            for x, a in zip(members, st.current))
        stage = replace(first, stage=n, members=members, visited=visited)
        plan = planner.plan(stage)
        kept = (visited, plan.routes) if plan.routes else None
        if plan.status in (DONE, UNREACHABLE):
            run.status = COMPLETE if plan.status == DONE else UNREACHABLE
            run.unreachable = plan.unreachable
            break
        before = tuple(m.ids[v] for v in st.verts)
        carried = tuple(mode == "event" and a == c for a, c in zip(plan.actions, st.current))
        finishers = st.play(plan.actions, mode, energy, run)
        run.stages.append(StageRecord(
            n, before, tuple(x.position for x in stage.members), plan.labels, carried,
            None if plan.cost is None else as_cost(plan.cost), plan.status,
            tuple(ids[i] for i in finishers), tuple(m.ids[v] for v in sorted(st.visited)),
            st.clock, stage))
    else:
        run.status = STAGE_CAP
    run.visited = tuple(m.ids[v] for v in sorted(st.visited))
    run.makespan = st.clock
    return run


def _first_stage(world: World, robots, game: str, energy: str, kind: str,
                 starts: dict[int, tuple[str, Point]] | None) -> StageInput:
    first = StageInput.initial(world, robots=robots, game=game, energy=energy, planner=kind)
    if not starts:
        return first
    members = tuple(Member.at(r, s, p) for r, (s, p) in sorted(starts.items()))
    order = [s.id for s in world.sectors]
    visited = tuple(sorted({s for s, _ in starts.values()} & set(world.goal), key=order.index))
    return replace(first, members=members, visited=visited)


class _State:
    """Where the robots are between stages, what they carry on with, and the clock."""

    def __init__(self, m: Model, first: StageInput):
        self.m = m
        self.ids = tuple(x.robot for x in first.members)
        self.verts = [m.index[x.vertex] for x in first.members]
        self.pos = [x.position for x in first.members]
        self.visited = {m.index[v] for v in first.visited}
        self.current: list[Action | None] = [None] * len(self.ids)
        self.clock = 0.0

    def members(self) -> tuple[Member, ...]:
        """The members as a stage input carries them (positions quantised)."""
        out = tuple(Member.at(r, self.m.ids[v], p) for r, v, p in zip(self.ids, self.verts, self.pos))
        self.pos = [x.position for x in out]
        return out

    def play(self, acts: tuple[Action, ...], mode: str, energy: str, run: Run) -> list[int]:
        """Drive one stage of `acts`; the robots that finished their action."""
        m, verts, pos = self.m, self.verts, self.pos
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
        for i in movers:
            self._drive(i, acts[i], ends[i], lengths[i], dt, i in finishers, energy, run)
        for i in finishers:
            v = verts[i]
            if v in m.goal and not m.is_door(v):
                if v in self.visited:
                    run.entries[self.ids[i]].append(m.ids[v])
                self.visited.add(v)
        self.current = [None if i in finishers else a for i, a in enumerate(acts)]
        self.clock += dt
        return finishers

    def _drive(self, i: int, a: Action, e: Point, length: float, dt: float, finishes: bool,
               energy: str, run: Run) -> None:
        m, p, r = self.m, self.pos[i], self.ids[i]
        if finishes:
            step, newp = length, e
        else:
            f = dt / length
            step, newp = dt, Point(p[0] + (e[0] - p[0]) * f, p[1] + (e[1] - p[1]) * f)
        edge = m.edges[(self.verts[i], a.target)]
        run.distance[r] += step
        run.energy[r] += step * (0.0 if energy == "graph" else edge.factor)
        self.pos[i] = newp
        if finishes:
            if energy == "graph":
                run.energy[r] += as_cost(edge.weight)
            self.verts[i] = a.target
