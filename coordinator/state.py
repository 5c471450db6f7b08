"""The coordinator's pure state machine: inputs in, stages / end / reports out.

No Zenoh, no clock, no I/O: every input method takes the current time `now` (seconds,
any monotonic origin) and returns a list of outputs, which the adapter (`node.py`)
logs and broadcasts in order. The rules are those of docs/protocol.md:

- members are the alive agents whose id is a world robot (other ids are ignored and
  counted); a member takes part in a stage only once worldsim has sent its pose;
- stage 1 (reason `start`) forms when the expected robots (the world's first N ids) are
  all members with poses and worldsim is alive; after a restart (a replayed log) the
  first stage (reason `restart`) forms when worldsim is alive, at least one member is
  alive, every member has a pose, `settle` seconds have passed since start and the
  adapter has released its hold (it holds while agents' state queries are out);
- stage n+1 forms on the first `done` / `failed` / `vertex` event of stage n from one
  of its members (duplicates, stale or future stage ids, non-members and events whose
  key names another robot are ignored and counted), and when a robot joins (once it
  has a pose) or a stage member leaves;
- evidence, not claims: visited grows by every goal sector a member's *pose* (worldsim's
  localisation) has been in, never by what an event says; an event whose vertex is not
  the one the poses show for its robot at its tick (the newest pose of that tick or at
  most POSE_MAX_AGE ticks before it) is dropped and counted
  (`event_vertex_mismatch`, `event_no_evidence`), and the stage it triggers places its
  robot at that pose, not at the position the event claims;
- a `failed` event naming door D sets o_D := o_D / 4, and below 0.01 to 0, when the pose
  of its tick shows its robot at D (in D or one of D's sectors, within DOOR_EVIDENCE_M of
  its centre; else `event_door_far`, and it counts like a timeout); a `failed`
  "timeout" of an action on edge (v, t) counts one failure of that edge (the stage
  input's `blocked`; the planners weigh and then leave out failing edges), a failure
  count returns to 0 when a pose shows a robot crossing the edge, and an edge that failed
  MAX_TRIES times in all stays counted for the rest of the run; a `vertex` event of an
  action on edge (v, t) that took its robot into a third vertex u counts one failure of
  (v, t) too once the same robot has taken that action from v into u DETOUR_FREE times
  (a loop, not a chance: a door disc that closes a narrow corridor, entered, left
  backwards, entered again), so no such loop runs forever;
- robots with a pose that are not members (their agents left) are the stage's bodies;
- a stage triggered by an event of tick T is formed once every member's pose has reached
  tick T (in lockstep the world waits for the event's robot), so its positions are those
  of tick T whatever the order in which samples arrive;
- the run ends when visited ⊇ goal (`complete`) or when no unexplored goal sector is
  reachable from any member's vertex in the graph the planners use for that stage
  (beliefs, bodies and failures: `Planner.model_for`) (`unreachable`);
- every member's `Status` for the current stage must carry the digest of the stage
  sent, and all members the same solution digest; disagreements are recorded.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field, replace

from shared.wire.messages import End, Event, Held, Pose, Status
from shared.core.model import INF, TRIES
from shared.core.planners import Planner
from shared.core.quant import qpos, qprob, unqprob
from shared.core.stage import Body, Member, StageInput, default_beliefs, world_digest
from shared.core.world import Point, World

__all__ = [
    "NewStage", "RunEnd", "Report", "Output", "RobotView", "CoordinatorState",
    "COMPLETE", "UNREACHABLE", "BELIEF_FLOOR", "BELIEF_FACTOR", "SENDER", "MAX_TRIES",
    "DETOUR_FREE",
    "DOOR_EVIDENCE_M", "POSE_HISTORY", "POSE_MAX_AGE",
]

COMPLETE, UNREACHABLE = "complete", "unreachable"
BELIEF_FACTOR = 4  # o := o / 4 on a failed event naming the door
BELIEF_FLOOR = 0.01  # below this a door is known closed (o = 0)
SENDER = "coordinator"
MAX_TRIES = 2 * TRIES  # failures of one edge over the whole run after which it stays out
DETOUR_FREE = 2  # times a robot's action may end up in the same third vertex uncounted
# a robot reporting door D closed must stand this close to D's centre (the controller
# judges a door within 1.3 m of it; the rest is margin for the robot's own size)
DOOR_EVIDENCE_M = 2.0
POSE_HISTORY = 256  # poses kept per robot to check an event against the pose of its tick
POSE_MAX_AGE = 10  # ticks (0.5 s at 20 Hz): the oldest pose that speaks for an event's tick
SEEN_MAX = 4096  # remembered events (duplicate detection); older stages' are forgotten first
IGNORED_MAX = 256  # distinct outsiders' ids counted by name; the rest under "(others)"
# s from the coordinator's start after which the first stage forms without the expected
# robots not here yet (they join later, each with a join stage)
START_WAIT = 60.0
# s an event of tick T waits for worldsim's word on who holds T (`Held`, lockstep) and
# for those robots' events: a bound for a lost sample, not a pacing
HOLD_WAIT_S = 1.0
HELD_TICKS = 8  # ticks whose holders are remembered
ROUTES_WAIT_S = 1.0  # `route`: an event's stage waits this long at most for members' routes


@dataclass(frozen=True, slots=True)
class NewStage:
    """A stage to append to the log, then broadcast."""

    input: StageInput
    reason: str
    tick: int

    @property
    def digest(self) -> str:
        return self.input.digest()


@dataclass(frozen=True, slots=True)
class RunEnd:
    """The run is over: publish `end`, write the summary, exit 0."""

    end: End


@dataclass(frozen=True, slots=True)
class Report:
    """Something worth a line on stdout (digest disagreement, ...)."""

    kind: str
    detail: dict


Output = NewStage | RunEnd | Report


@dataclass(slots=True)
class RobotView:
    """What the coordinator knows about one world robot."""

    robot: int
    alive: bool = False
    pose: Pose | None = None
    distance: float = 0.0
    energy: float = 0.0
    plan_ms: float = 0.0
    status_stage: tuple[int, int] | None = None
    action: str = ""
    # `route`: (stage id, its route, its action "<op> <target>") from its status of that stage
    route: tuple[tuple[int, int], tuple[str, ...], str] | None = None


@dataclass(slots=True)
class _StageChecks:
    """Digests seen from members' statuses for the current stage."""

    inputs: dict[int, str] = field(default_factory=dict)
    solutions: dict[int, str] = field(default_factory=dict)
    reported_input: set[int] = field(default_factory=set)
    reported_solution: bool = False


class CoordinatorState:
    """Membership, poses, visited set, door beliefs and the stage counter of one run."""

    def __init__(self, world: World, team: str = "default", robots: int | None = None, *,
                 epoch: int = 1, next_stage: int = 1, visited: tuple[str, ...] | None = None,
                 beliefs: dict[str, int] | None = None, restart: bool = False,
                 settle: float = 0.5, now: float = 0.0, game: str = "team",
                 energy: str = "physical", planner: str = "game",
                 start_wait: float = START_WAIT):
        ids = [r.id for r in world.robots]
        n = len(ids) if robots is None else robots
        if not 1 <= n <= len(ids):
            raise ValueError(f"--robots {n}: world {world.name!r} has {len(ids)} robots")
        self.world = world
        self.team = team
        self.expected: tuple[int, ...] = tuple(ids[:n])
        self.world_ids = frozenset(ids)
        self.world_digest = world_digest(world)
        self.order = [s.id for s in world.sectors]
        self.vertex_ids = frozenset(self.order) | {d.id for d in world.doors}
        self.goal: tuple[str, ...] = tuple(world.goal)
        self._goal_set = frozenset(self.goal)
        self.epoch = epoch
        self.next_stage = next_stage
        self.restart = restart
        self.settle = settle
        self.start_wait = start_wait
        self.started_at = now
        self.missing_at_start: tuple[int, ...] = ()  # expected robots the first stage went without
        self.game, self.energy, self.planner = game, energy, planner
        self.visited: set[str] = set(v for v in (visited or ()) if v in self._goal_set)
        self.beliefs: dict[str, int] = dict(default_beliefs(world))
        if beliefs:
            self.beliefs.update({d: p for d, p in beliefs.items() if d in self.beliefs})
        self.robots: dict[int, RobotView] = {r: RobotView(r) for r in ids}
        self.worldsim_alive = False
        self.current: NewStage | None = None
        self.stages_sent = 0
        self.reasons: Counter[str] = Counter()
        self.drops: Counter[str] = Counter()
        self.ignored_ids: Counter[str] = Counter()
        self.disagreements: list[dict] = []
        self.ended: RunEnd | None = None
        self.t_first: float | None = None  # simulated time at the first stage of this run
        self.t_last: float | None = None
        self._checks = _StageChecks()
        self._seen_events: set[tuple] = set()
        self._history: dict[int, deque] = {r: deque(maxlen=POSE_HISTORY) for r in ids}
        self._planner = Planner(world)
        self.failures: dict[tuple[str, str], int] = {}  # edge -> failures since last crossed
        self.tries: Counter[tuple[str, str]] = Counter()  # edge -> failures in the whole run
        # events of the stage waiting for poses (`route`: routes too, <= ROUTES_WAIT_S; holds:
        # the tick's other events, <= HOLD_WAIT_S) in arrival order; the first backed forms it
        self._deferred: tuple[list[Event], float] | None = None  # (events, when the first came)
        # lockstep worldsim says who holds a tick (`Held`, learned from its world state):
        # then the stage of a tick's events waits for all of them and is formed from the
        # lowest robot id's, so it does not depend on which arrives first
        self.holds = False
        self._held: dict[int, tuple[int, ...]] = {}  # tick -> robots holding it
        self._failed: list[Event] = []  # failed and vertex events of the stage, not learned yet
        self._detours: Counter[tuple[int, str, str, str]] = Counter()  # (robot, v, t, u) -> times
        self.held = False  # the adapter holds the first stage back (restart recovery)
        self.world_lost = False  # worldsim went away mid-run; restage from its new poses

    @classmethod
    def resume(cls, world: World, team: str, robots: int | None, replay, now: float,
               **kw) -> "CoordinatorState":
        """The state a process starts with, given what its stage log replayed.

        epoch = last epoch + 1 and stages continue from the last one + 1, always. A log
        whose last record is a stage is a crashed run: its visited set and beliefs are
        kept, the first stage (reason `restart`) is held until `release()`. An empty log,
        or one whose last record is an `end`, starts a fresh run (reason `start`).
        """
        restart = bool(replay.records) and not replay.ended
        st = cls(world, team, robots, epoch=replay.epoch + 1, next_stage=replay.stage + 1,
                 visited=tuple(replay.visited) if restart else None,
                 beliefs=dict(replay.beliefs) if restart else None, restart=restart,
                 now=now, **kw)
        st.held = restart
        return st

    # ---- inputs -------------------------------------------------------------

    def on_join(self, ident: str, now: float) -> list[Output]:
        """An agent's liveliness token appeared."""
        rid = self._robot_id(ident)
        if rid is None or self.ended:
            return []
        rv = self.robots[rid]
        if rv.alive:
            return []
        rv.alive = True
        if rv.pose is not None:
            self._visit(rv.pose.vertex)
        return self._after_membership("join", now)

    def on_leave(self, ident: str, now: float) -> list[Output]:
        """An agent's liveliness token vanished."""
        rid = self._robot_id(ident, count=False)
        if rid is None or self.ended or not self.robots[rid].alive:
            return []
        self.robots[rid].alive = False
        return self._after_membership("leave", now)

    def on_worldsim(self, alive: bool, now: float) -> list[Output]:
        """worldsim's token came or went. Once a stage exists, losing worldsim forgets
        every pose (a restarted worldsim is a new simulation: robots at their starts,
        tick 0); the stage after its return (reason `restart`) is built from its new
        poses once every alive member has one. The visited set is kept."""
        self.worldsim_alive = alive
        if not alive:
            if self.current is not None and not self.ended:
                self.world_lost = True
                for rv in self.robots.values():
                    rv.pose = None
                for h in self._history.values():
                    h.clear()
            return []
        return self.on_tick(now)

    def on_pose(self, pose: Pose, now: float, key_robot: int | None = None) -> list[Output]:
        """A worldsim pose; `key_robot` is the robot id in the sample's key."""
        if key_robot is not None and key_robot != pose.robot:
            self.drops["pose_foreign"] += 1
            return []
        if pose.robot not in self.world_ids:
            self.drops["pose_unknown_robot"] += 1
            return []
        if pose.vertex not in self.vertex_ids:
            self.drops["pose_bad_vertex"] += 1
            return []
        if self.ended:
            return []
        rv = self.robots[pose.robot]
        old = rv.pose
        had_pose = old is not None
        rv.pose = pose
        self._history[pose.robot].append(pose)
        if old is not None and old.vertex != pose.vertex:
            self._crossed(old.vertex, pose.vertex)
        self.t_last = pose.t if self.t_last is None else max(self.t_last, pose.t)
        grew = rv.alive and self._visit(pose.vertex)
        if self.world_lost:
            if not self.worldsim_alive or any(v.alive and v.pose is None
                                              for v in self.robots.values()):
                return []
            self.world_lost = False
            return self._restage("restart", now)
        if self.current is None:
            return self.on_tick(now)
        if rv.alive and not had_pose and not self._in_stage(pose.robot):
            return self._restage("join", now)
        if self._deferred is not None:
            out = self._try_deferred(now)
            if self._deferred is None:
                return out
        if grew:
            return self._check_end()
        return []

    def on_event(self, ev: Event, now: float, key_robot: int | None = None) -> list[Output]:
        """An agent's event: the first done/failed/vertex of the current stage restages."""
        if key_robot is not None and key_robot != ev.robot or ev.sender != str(ev.robot):
            self.drops["event_foreign"] += 1
            return []
        if ev.robot not in self.world_ids:
            self.drops["event_unknown_robot"] += 1
            return []
        if self.ended:
            return []
        if ev.vertex not in self.vertex_ids:
            self.drops["event_bad_vertex"] += 1
            return []
        cur = self.current
        if cur is None:
            self.drops["event_future"] += 1
            return []
        if self.world_lost:  # sensed in a world that is gone: the restart stage decides
            self.drops["event_world_lost"] += 1
            return []
        if not self.robots[ev.robot].alive or not self._in_stage(ev.robot):
            self.drops["event_not_member"] += 1
            return []
        sid = (ev.epoch, ev.stage)
        cid = (cur.input.epoch, cur.input.stage)
        seen = (ev.robot, ev.epoch, ev.stage, ev.event)
        if sid < cid:
            self.drops["event_duplicate" if seen in self._seen_events else "event_stale"] += 1
            self._remember(seen, cid)
            return []
        if sid > cid:
            self.drops["event_future"] += 1
            return []
        self._remember(seen, cid)
        if self._deferred is None:
            self._deferred = ([ev], now)
        else:
            self._deferred[0].append(ev)
        return self._try_deferred(now)

    def on_held(self, held: Held, now: float) -> list[Output]:
        """worldsim: every live agent has answered tick `held.tick` but these, which hold it."""
        if held.sender != "worldsim":
            self.drops["held_foreign"] += 1
            return []
        self._held[held.tick] = held.robots
        while len(self._held) > HELD_TICKS:
            del self._held[min(self._held)]
        return self._try_deferred(now) if self._deferred is not None else []

    def _holders_in(self, evs: list[Event], now: float) -> bool:
        """Every event of the earliest tick a waiting event names is here: worldsim said who
        holds that tick and each of them that is a member has sent its event (or HOLD_WAIT_S
        passed: a lost sample must not stall the team). True without holds."""
        ticks = [ev.tick for ev in evs if ev.tick >= 0]  # -1: no tick said, nothing to wait for
        if not self.holds or not ticks:
            return True
        tick = min(ticks)
        if now - self._deferred[1] >= HOLD_WAIT_S:
            if tick not in self._held:  # counted once: the tick is remembered as waited for
                self.drops["held_wait_over"] += 1
                self._held[tick] = ()
            return True
        held = self._held.get(tick)
        if held is None:
            return False
        have = {ev.robot for ev in evs if ev.tick == tick}
        return all(r in have for r in held if self._in_stage(r) and self.robots[r].alive)

    def _try_deferred(self, now: float) -> list[Output]:
        """Form the stage of the first waiting event the poses back, once every member's
        pose has reached its tick and, under `route`, every member has reported its route
        for the current stage (so a stage that brings nothing new carries them:
        `_commitments`) or the wait is over. Members publish their status before their
        first command of a stage, so in lockstep the routes are there before any event of
        it: the wait is a bound. An event the poses do not back is dropped and counted
        (`_evident`) and the next one waiting is looked at: none is lost."""
        evs, since = self._deferred
        if self.planner == "route" and not self._routes_reported() and now < since + ROUTES_WAIT_S:
            return []
        if not self._holders_in(evs, now):
            return []
        if self.holds:  # the canonical order: tick, then robot id
            evs.sort(key=lambda ev: (ev.tick, ev.robot))
        while evs:
            ev = evs[0]
            if ev.tick >= 0 and not self._poses_reached(ev.tick):
                return []
            evs.pop(0)
            if self._evident(ev):
                others: frozenset[int] = frozenset()
                if self.holds:  # the tick's other events: learned from in the same stage
                    same = [e for e in evs if e.tick == ev.tick]
                    for e in same:
                        evs.remove(e)
                    others = frozenset(e.robot for e in same if self._evident(e))
                return self._restage(ev.event, now, sender=ev, others=others)
        self._deferred = None
        return []

    def _plausible(self, st: Status) -> tuple[tuple[str, ...], str]:
        """A status's route and action, if they can be a plan's: distinct unexplored goal
        sectors, and one operator naming a vertex of the world; else none (counted), so a
        faulty agent cannot grow every quiet stage with what it sends."""
        route, doing = st.route, st.doing
        cur = self.current.input  # the stage the status is for: its unexplored sectors (a
        # sector visited since makes the next stage carry no routes anyway)
        left = set(cur.goal) - set(cur.visited)
        if len(set(route)) != len(route) or not set(route) <= left:
            self.drops["status_bad_route"] += 1
            route = ()
        op, _, target = doing.partition(" ")
        if doing and (op not in ("FD", "TD", "GT") or target not in self.vertex_ids):
            self.drops["status_bad_action"] += 1
            doing = ""
        return route, doing

    def _routes_reported(self) -> bool:
        cid = (self.current.input.epoch, self.current.input.stage)
        return all((rv := self.robots[m.robot]).route is not None and rv.route[0] == cid
                   for m in self.current.input.members)

    def on_status(self, st: Status, now: float, key_robot: int | None = None) -> list[Output]:
        """An agent's status: its metrics, and the digest checks of the current stage."""
        if key_robot is not None and key_robot != st.robot or st.sender != str(st.robot):
            self.drops["status_foreign"] += 1
            return []
        if st.robot not in self.world_ids:
            self.drops["status_unknown_robot"] += 1
            return []
        rv = self.robots[st.robot]
        rv.distance, rv.energy, rv.plan_ms = st.distance, st.energy, st.plan_ms
        rv.status_stage, rv.action = (st.epoch, st.stage), st.action
        cur = self.current
        if self.ended or cur is None or (st.epoch, st.stage) != (cur.input.epoch, cur.input.stage):
            return []
        if not self._in_stage(st.robot):
            return []
        if st.input_digest == cur.input.digest():
            rv.route = ((st.epoch, st.stage), *self._plausible(st))
        out = self._check_digests(st)
        if self._deferred is not None:
            out += self._try_deferred(now)
        return out

    def on_tick(self, now: float) -> list[Output]:
        """Time passes: form the first stage when its conditions hold, or a deferred one
        whose wait for routes is over."""
        if self._deferred is not None and not self.ended and not self.world_lost:
            return self._try_deferred(now)
        if self.ended or self.current is not None or self.held or not self.worldsim_alive:
            return []
        posed = [r for r, v in self.robots.items() if v.alive and v.pose is not None]
        if self.restart:
            alive = [r for r, v in self.robots.items() if v.alive]
            if not posed or now - self.started_at < self.settle:
                return []
            if len(posed) != len(alive) and now - self.started_at < self.start_wait:
                return []  # an alive agent whose robot has no pose (yet) holds it, a while
            reason = "restart"
        else:
            missing = tuple(r for r in self.expected if r not in posed)
            if missing:
                # a robot that never comes (its agent died while starting) must not hold
                # the team forever: after the start wait, start with whoever is here
                if now - self.started_at < self.start_wait or not any(
                        r in posed for r in self.expected):
                    return []
                self.missing_at_start = missing
            reason = "start"
        return self._restage(reason, now)

    def adopt_epoch(self, epoch: int, stage: int) -> bool:
        """An agent holds stage (epoch, stage) at or beyond our epoch (the stage log was
        lost): continue above it, as a restart. Only before the first stage."""
        if self.current is not None or epoch < self.epoch:
            return False
        self.epoch = epoch + 1
        self.next_stage = max(self.next_stage, stage + 1)
        self.restart = True
        return True

    def release(self) -> None:
        """Let the first stage form (the adapter has finished its recovery queries)."""
        self.held = False

    def merge_visited(self, sectors, now: float = 0.0) -> list[Output]:
        """Union an agent's reported visited set into ours (restart recovery)."""
        for s in sectors:
            if isinstance(s, str):
                self._visit(s)
        return [] if self.current is None else self._check_end()

    # ---- queries ------------------------------------------------------------

    @property
    def members(self) -> tuple[int, ...]:
        """Alive world robots with a pose, sorted: who the next stage is built from."""
        return tuple(sorted(r for r, v in self.robots.items() if v.alive and v.pose is not None))

    @property
    def visited_ordered(self) -> tuple[str, ...]:
        return tuple(s for s in self.order if s in self.visited)

    def unexplored(self) -> tuple[str, ...]:
        return tuple(g for g in self.goal if g not in self.visited)

    def snapshot(self) -> dict:
        """Everything the state queryable and the summary show (msgpack/JSON friendly)."""
        cur = self.current
        robots = {}
        for r, v in self.robots.items():
            p = v.pose
            robots[str(r)] = {
                "alive": v.alive, "expected": r in self.expected, "member": self._in_stage(r),
                "vertex": p.vertex if p else None, "x": p.x if p else None,
                "y": p.y if p else None, "tick": p.tick if p else None,
                "distance": v.distance, "energy": v.energy, "plan_ms": v.plan_ms,
                "status_stage": list(v.status_stage) if v.status_stage else None,
                "action": v.action,
            }
        return {
            "team": self.team, "world": self.world.name, "world_digest": self.world_digest,
            "epoch": self.epoch,
            "stage": cur.input.stage if cur else None,
            "reason": cur.reason if cur else None,
            "tick": cur.tick if cur else None,
            "stage_digest": cur.digest if cur else None,
            "members": [m.robot for m in cur.input.members] if cur else [],
            "expected": list(self.expected),
            "worldsim_alive": self.worldsim_alive,
            "robots": robots,
            "visited": list(self.visited_ordered),
            "goal": list(self.goal),
            "beliefs": {d: unqprob(p) for d, p in self.beliefs.items()},
            "stages_sent": self.stages_sent,
            "reasons": dict(self.reasons),
            "disagreements": [dict(d) for d in self.disagreements],
            "drops": dict(self.drops),
            "ignored_ids": dict(self.ignored_ids),
            "failures": [[a, b, c, self.tries[(a, b)]] for (a, b), c in sorted(self.failures.items())],
            "bodies": [m.robot for m in cur.input.bodies] if cur else [],
            "status": self.ended.end.status if self.ended else "running",
            "unreachable": list(self.ended.end.unreachable) if self.ended else [],
        }

    # ---- rules --------------------------------------------------------------

    def _robot_id(self, ident: str, count: bool = True) -> int | None:
        try:
            rid = int(ident)
        except (TypeError, ValueError):
            rid = None
        if rid is None or rid not in self.world_ids or str(rid) != str(ident):
            if count:
                name = str(ident)[:64]
                if name not in self.ignored_ids and len(self.ignored_ids) >= IGNORED_MAX:
                    name = "(others)"
                self.ignored_ids[name] += 1
                self.drops["agent_unknown_id"] += 1
            return None
        return rid

    def _remember(self, seen: tuple, cid: tuple[int, int]) -> None:
        """Remember an event for duplicate detection, within SEEN_MAX: when full, forget
        those of stages more than 16 before the current one (then all but the current's)."""
        self._seen_events.add(seen)
        if len(self._seen_events) > SEEN_MAX:
            for keep in ((cid[0], cid[1] - 16), cid):
                self._seen_events = {x for x in self._seen_events if (x[1], x[2]) >= keep}
                if len(self._seen_events) <= SEEN_MAX // 2:
                    break

    def _in_stage(self, robot: int) -> bool:
        cur = self.current
        return cur is not None and any(m.robot == robot for m in cur.input.members)

    def _visit(self, vertex: str) -> bool:
        if vertex in self._goal_set and vertex not in self.visited:
            self.visited.add(vertex)
            return True
        return False

    def _learn(self) -> None:
        """Learn from the current stage's failures, each by its own rule and evidence.

        "door closed" is evidence that door D is closed (o_D := o_D / 4) only when the
        poses of the event's tick show no other robot in D's disc; with one there, what the
        sensors saw is that robot: the failure counts on the edge, like a timeout."""
        cur, failed, self._failed = self.current, self._failed, []
        for ev in failed:
            if ev.event == "vertex":
                self._learn_detour(ev, cur)
            elif ev.door and ev.door not in self.beliefs:
                self.drops["event_unknown_door"] += 1
            elif ev.door and not self._door_evident(ev):
                self.drops["event_door_far"] += 1  # no evidence for the door: an edge failure
                self._learn_timeout(ev, cur)
            elif ev.door and not self._robot_in_door(ev.door, ev.robot):
                self._drop_belief(ev.door)
            elif ev.door or ev.reason == "timeout":
                self._learn_timeout(ev, cur)

    def _robot_in_door(self, door: str, but: int) -> bool:
        d = self.world.door(door)
        reach = d.radius + self.world.params.robot_diameter
        return any(v.pose is not None and r != but
                   and (v.pose.x - d.cx) ** 2 + (v.pose.y - d.cy) ** 2 < reach ** 2
                   for r, v in self.robots.items())

    def _learn_detour(self, ev: Event, cur: NewStage) -> None:
        """A robot's action on edge (v, t) took it into a third vertex u: past DETOUR_FREE
        times for the same robot, v, t and u, a failure of (v, t)."""
        if not ev.target:  # a waiting robot pushed aside: no action, no edge
            return
        me = next(m for m in cur.input.members if m.robot == ev.robot)
        key = (ev.robot, me.vertex, ev.target, ev.vertex)
        self._detours[key] += 1
        if self._detours[key] > DETOUR_FREE:
            self._learn_timeout(ev, cur)

    def _learn_timeout(self, ev: Event, cur: NewStage) -> None:
        """One more failure of the edge the robot's action was on (no cause is known)."""
        me = next(m for m in cur.input.members if m.robot == ev.robot)
        if ev.target not in self.vertex_ids or ev.target == me.vertex:
            self.drops["event_bad_target"] += 1
            return
        edge = (me.vertex, ev.target)
        self.failures[edge] = self.failures.get(edge, 0) + 1
        self.tries[edge] += 1

    def _crossed(self, a: str, b: str) -> None:
        """A pose shows a robot gone from a to b: the edge is passable again, unless it
        failed MAX_TRIES times in this run (then it stays out: no failure repeats forever)."""
        if (a, b) in self.failures and self.tries[(a, b)] < MAX_TRIES:
            del self.failures[(a, b)]

    def _pose_at(self, robot: int, tick: int) -> Pose | None:
        """worldsim's pose of `robot` at `tick` (the newest for tick -1), from the history:
        the newest of that tick or before it, at most POSE_MAX_AGE ticks older (a real
        robot's pose source need not stamp every tick; in simulation every tick has its
        own). None when there is none: a pose of a later tick is never evidence."""
        hist = self._history[robot]
        if tick < 0:
            return hist[-1] if hist else None
        p = next((p for p in reversed(hist) if p.tick <= tick), None)
        return p if p is not None and tick - p.tick <= POSE_MAX_AGE else None

    def _evident(self, ev: Event) -> bool:
        """The poses back the event: its robot was in the vertex it claims at its tick.
        Otherwise it is dropped and counted and triggers nothing."""
        p = self._pose_at(ev.robot, ev.tick)
        if p is None:
            self.drops["event_no_evidence"] += 1
            return False
        if p.vertex != ev.vertex:
            self.drops["event_vertex_mismatch"] += 1
            return False
        if ev.event in ("failed", "vertex"):
            self._failed.append(ev)  # learned from at the restage, by its own rule
        return True

    def _door_evident(self, ev: Event) -> bool:
        """The pose of the event's tick shows its robot at the door it reports closed."""
        d, p = self.world.door(ev.door), self._pose_at(ev.robot, ev.tick)
        return (p is not None and p.vertex in (d.id, *d.sectors)
                and (p.x - d.cx) ** 2 + (p.y - d.cy) ** 2 <= (d.radius + DOOR_EVIDENCE_M) ** 2)

    def _poses_reached(self, tick: int) -> bool:
        return all(self.robots[r].pose.tick >= tick for r in self.members)

    def _drop_belief(self, door: str) -> None:
        o = unqprob(self.beliefs[door]) / BELIEF_FACTOR
        self.beliefs[door] = 0 if o < BELIEF_FLOOR else qprob(o)

    def _after_membership(self, reason: str, now: float) -> list[Output]:
        if self.world_lost:
            return []  # the stage after worldsim's return has the membership then
        if self.current is None:
            return self.on_tick(now)
        in_stage = {m.robot for m in self.current.input.members}
        if set(self.members) == in_stage:
            return []  # e.g. a joiner without a pose yet: its first pose restages
        return self._restage(reason, now)

    def _check_end(self) -> list[Output]:
        members = self.members
        if self.ended or (not members and self.unexplored()):
            return []  # nobody to explore with: wait for a join, do not give up
        return self._check_end_for(self._stage_input(members, None))

    def _end(self, status: str, unreachable: tuple[str, ...]) -> list[Output]:
        cur = self.current
        end = End(sender=SENDER, epoch=self.epoch,
                  stage=cur.input.stage if cur else max(self.next_stage - 1, 0),
                  status=status, visited=self.visited_ordered, unreachable=tuple(unreachable))
        self.ended = RunEnd(end)
        return [self.ended]

    def _restage(self, reason: str, now: float, sender: Event | None = None,
                 others: frozenset[int] = frozenset()) -> list[Output]:
        """The next stage; `sender` the event that forms it, `others` the robots whose
        events of the same tick it takes in too (they finished their operators as well).
        None after the end: an event that was still waiting (for its tick's Held, say)
        when a pose visited the last goal sector forms nothing."""
        if self.ended:
            self._deferred = None
            return []
        if self._deferred is not None:
            if self._deferred[0]:  # events of the old stage that lost the race
                self.drops["event_stale"] += len(self._deferred[0])
            self._deferred = None
        self._learn()
        members = self.members
        if not members:
            return []  # no stage without members; the next join forms one
        si = self._stage_input(members, sender, others)
        ends = self._check_end_for(si)
        if ends:
            return ends
        ns = NewStage(si, reason, max(self.robots[r].pose.tick for r in members))
        self.next_stage += 1
        self.current = ns
        self.stages_sent += 1
        self.reasons[reason] += 1
        self._checks = _StageChecks()
        if self.t_first is None:
            self.t_first = self.t_last
        return [ns]

    def _stage_input(self, members, sender: Event | None,
                     others: frozenset[int] = frozenset()) -> StageInput:
        ms = []
        for r in members:
            p = self.robots[r].pose
            if sender is not None and sender.robot == r:  # the pose of its event's tick
                p = self._pose_at(r, sender.tick) or p
            ms.append(Member.at(r, p.vertex, Point(p.x, p.y)))
        ms = self._commitments(ms)
        if self.planner == "route" and self.current is not None:
            ms = self._in_progress(ms, sender, others)
        bodies = tuple(Body(r, qpos(v.pose.x), qpos(v.pose.y)) for r, v in sorted(self.robots.items())
                       if v.pose is not None and r not in members)
        blocked = tuple(sorted((a, b, c) for (a, b), c in self.failures.items() if c > 0))
        return StageInput(team=self.team, epoch=self.epoch, stage=self.next_stage,
                          world=self.world_digest, members=tuple(ms),
                          visited=self.visited_ordered, goal=self.goal,
                          beliefs=tuple((d.id, self.beliefs[d.id]) for d in self.world.doors),
                          game=self.game, energy=self.energy, planner=self.planner,
                          bodies=bodies, blocked=blocked)

    def _commitments(self, ms: list[Member]) -> list[Member]:
        """When the stage brings nothing else new (same visited set, beliefs and members as
        the stage before): mark where each member has just come from, and, under `route`,
        carry every member's route of the stage before if all of them reported one."""
        prev = self.current.input if self.current is not None else None
        beliefs = tuple((d.id, self.beliefs[d.id]) for d in self.world.doors)
        if (prev is None or prev.visited != self.visited_ordered or prev.beliefs != beliefs
                or [m.robot for m in prev.members] != [m.robot for m in ms]):
            return ms
        ms = [replace(m, came_from=old.vertex) if old.vertex != m.vertex else m
              for m, old in zip(ms, prev.members)]
        if self.planner == "route" and self._routes_reported():
            ms = [replace(m, route=self.robots[m.robot].route[1]) for m in ms]
        return ms

    def _in_progress(self, ms: list[Member], sender: Event | None,
                     others: frozenset[int] = frozenset()) -> list[Member]:
        """Under `route`: every member but the robots whose events form the stage carries
        the action its status of the current stage reported (`Member.doing`); the planner
        lets it finish that operator first (ignored where it is finished or no longer
        admissible)."""
        cid = (self.current.input.epoch, self.current.input.stage)
        out = []
        for m in ms:
            rep = self.robots[m.robot].route
            if rep is not None and rep[0] == cid and rep[2] and m.robot not in others and (
                    sender is None or sender.robot != m.robot):
                m = replace(m, doing=rep[2])
            out.append(m)
        return out

    def _check_end_for(self, si: StageInput) -> list[Output]:
        if self.ended:
            return []
        left = self.unexplored()
        if not left:
            return self._end(COMPLETE, ())
        m = self._planner.model_for(si)
        vs = [m.index[x.vertex] for x in si.members]
        if not any(m.dist[v, m.index[u]] != INF for v in vs for u in left):
            return self._end(UNREACHABLE, left)
        return []

    def _check_digests(self, st: Status) -> list[Output]:
        cur = self.current
        c = self._checks
        out: list[Output] = []
        c.inputs[st.robot] = st.input_digest
        c.solutions[st.robot] = st.solution_digest
        if st.input_digest != cur.digest and st.robot not in c.reported_input:
            c.reported_input.add(st.robot)
            d = {"kind": "input", "epoch": cur.input.epoch, "stage": cur.input.stage,
                 "robots": [st.robot], "expected": cur.digest,
                 "digests": {str(st.robot): st.input_digest}}
            self.disagreements.append(d)
            out.append(Report("disagreement", d))
        if len(set(c.solutions.values())) > 1:
            groups: dict[str, list[int]] = {}
            for r, s in sorted(c.solutions.items()):
                groups.setdefault(s, []).append(r)
            d = {"kind": "solution", "epoch": cur.input.epoch, "stage": cur.input.stage,
                 "robots": sorted(c.solutions), "digests": {s: rs for s, rs in groups.items()}}
            if not c.reported_solution:
                c.reported_solution = True
                self.disagreements.append(d)
                out.append(Report("disagreement", d))
            else:  # keep the record current as more statuses arrive
                for i in range(len(self.disagreements) - 1, -1, -1):
                    old = self.disagreements[i]
                    if old["kind"] == "solution" and (old["epoch"], old["stage"]) == (
                            cur.input.epoch, cur.input.stage):
                        self.disagreements[i] = d
                        break
        return out
