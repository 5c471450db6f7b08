"""One robot's process: planner replica + behaviour controller, wired to Zenoh.

Inputs arrive through one inbox (callbacks only enqueue raw samples), drained by a
single loop that owns all state: stages are planned when they arrive, every scan of
this robot is answered by exactly one command (lockstep), events are reported once per
stage. See docs/protocol.md.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field

import msgpack
import zenoh

from agent.body import make_body
from agent.controller import Controller
from agent.parking import park_spots
from shared.wire import keys
from shared.wire.auth import Keyring, Presence, token_nonce
from shared.core.actions import WAIT, Action
from shared.wire.messages import (Beat, DecodeError, DropCounter, End, Event, Scan, Stage, Status,
                             decode, encode)
from shared.core.model import INF
from shared.core.planners import DONE, UNREACHABLE, Planner, PlanError
from shared.core.quant import qpos
from shared.core.stage import StageInput
from shared.wire.runtime import Beater, beat_lease, team_session
from shared.wire.transport import DEFAULT_LEASE_MS, Inbox, ZenohArgs
from shared.core.world import Point, World

__all__ = ["AgentConfig", "Agent", "run_agent"]

_STAGE, _END, _COORD, _BEAT = "stage", "end", "coordinator", "beat"
# who may send them (the body checks its own)
_FROM = {_STAGE: "coordinator", _END: "coordinator", _BEAT: "coordinator"}
_TO_TEAM = ("coordinator", "observer")  # who reads ours


@dataclass(frozen=True, slots=True)
class AgentConfig:
    robot: int
    zenoh: ZenohArgs
    max_speed: float = 0.5
    progress_timeout: float = 8.0
    # wall seconds a scan may wait for the stage it announces while the coordinator is
    # alive (in lockstep the world waits with it, so load never changes what happens)
    stage_wait: float = 30.0
    stale_wait: float = 10.0  # wall seconds a stale stage is held still before acting again
    verbose: bool = True
    keys: Keyring = field(default_factory=Keyring.none)  # shared.wire.auth
    body: str = "worldsim"  # or "ros2" (agent.body; `ros` is its shared.wire.ros2.RosBodyConfig)
    ros: object = None


@dataclass
class _Held:
    """The stage this replica acts on and its own part of the plan."""

    stage: StageInput | None = None
    sid: tuple[int, int] = (-1, -1)
    action: Action = WAIT
    vertex: int = -1
    label: str = "W()"
    solution: str = ""
    reported: bool = False
    plan_ms: float = 0.0
    park: tuple[float, float] | None = None  # with Wait: where to stand (agent.parking)
    bodies: tuple[tuple[float, float], ...] = ()  # robots that left the team
    route: tuple[str, ...] = ()  # `route`: its own route's goal sectors (Status.route)


@dataclass
class _Odometry:
    last: Point | None = None
    distance: float = 0.0
    energy: float = 0.0


@dataclass
class _Cpu:
    """This process's CPU seconds in planned stages (main thread): decoding and checking
    the stage, planning it (and parking), publishing the status (benchmarks/stage_latency.py)."""

    stages: int = 0
    decode: float = 0.0
    plan: float = 0.0
    publish: float = 0.0

    def add(self, decode: float, plan: float, publish: float) -> None:
        self.stages += 1
        self.decode += decode
        self.plan += plan
        self.publish += publish

    def snapshot(self) -> dict:
        return {"stages": self.stages, "decode": self.decode, "plan": self.plan,
                "publish": self.publish}


class Agent:
    """The agent's state machine; `handle_*` are called by the loop only."""

    def __init__(self, cfg: AgentConfig, world: World, session):
        self.cfg = cfg
        self.world = world
        self.team = cfg.zenoh.team
        self.robot = cfg.robot
        self.planner = Planner(world, bodies=True)
        self.model = self.planner.model()
        self.controller = Controller(self.model, max_speed=cfg.max_speed,
                                     progress_timeout=cfg.progress_timeout)
        self.session = session
        self.drops = DropCounter()
        self.cpu = _Cpu()
        self.held = _Held()
        self.pending: tuple[int, _Held] | None = None  # (tick it was built at, plan)
        # a pending stage overtaken, before the scan after its tick, by a stage of a later
        # tick: still the one to act on at that scan (stages of consecutive ticks)
        self.due: tuple[int, _Held] | None = None
        self.visited: set[str] = set()
        self.vertex: int | None = None
        self.odo = _Odometry()
        self.ended = False
        self.coordinator_alive = False
        # the coordinator's token and beats; a restarted coordinator's token replaces the old
        self._coordinator = Presence(beat_lease(cfg.zenoh.lease_ms), bound=cfg.keys.enabled)
        self.trapped = False  # nothing left to explore is reachable from this robot
        self.last_tick = 0
        # after a hang or a worldsim restart the held stage is stale: stand still until
        # a newer stage arrives (the coordinator restages on our rejoin / the world's return)
        self.stale: tuple[int, int] | None = None  # the stage id that became stale
        self.stale_since = 0.0
        self._restart_op = False  # after a stale stage the next operator starts afresh
        self._lock = threading.Lock()
        self._snapshot: dict = {}
        self.keys = cfg.keys
        self.body = make_body(cfg, self.model, session, self.drops)
        self.pub_status = session.declare_publisher(keys.status(self.team, self.robot))
        self.pub_event = session.declare_publisher(keys.event(self.team, self.robot), express=True)

    # ---- stages -------------------------------------------------------------

    def handle_stage(self, payload: bytes) -> bool:
        """Plan a newer stage at once (the replica holds its new action); the controller
        switches at the first scan after the stage's tick (docs/protocol.md)."""
        c0 = time.thread_time()
        try:
            msg = decode(payload, Stage)
            if msg.sender != "coordinator":
                raise DecodeError("stage not sent by the coordinator")
            stage = StageInput.decode(msg.input)
            if (stage.epoch, stage.stage) != (msg.epoch, msg.stage) or stage.team != self.team:
                raise DecodeError("stage header and input disagree")
            _check_stage(stage, self.world)
        except (DecodeError, ValueError):
            self.drops.drop("stage")
            return False
        sid = (stage.epoch, stage.stage)
        if sid <= self.newest:
            self.drops.drop("stage-stale")
            return False
        if stage.world != self.planner.digest:
            self.drops.drop("stage-world")
            return False
        self.visited |= set(stage.visited)
        me = next((m for m in stage.members if m.robot == self.robot), None)
        t0, c1 = time.perf_counter(), time.thread_time()
        park = None
        if me is None:  # not a member of this stage: stand still
            nxt = _Held(stage, sid, WAIT, self.vertex if self.vertex is not None else 0, "W()")
        else:
            try:
                plan = self.planner.plan(stage)
            except PlanError:
                self.drops.drop("stage-unplannable")
                return False
            v = self.model.index[me.vertex]
            act = plan.action_of(self.robot) if plan.status not in (DONE, UNREACHABLE) else WAIT
            nxt = _Held(stage, sid, act, v, self.model.label(v, act), plan.solution_digest)
            acts = plan.actions if plan.status not in (DONE, UNREACHABLE) else (WAIT,) * len(plan.robots)
            park = acts if act.is_wait else None
            nxt.bodies = tuple(b.position for b in stage.bodies)
            if plan.routes:
                nxt.route = plan.routes[plan.robots.index(self.robot)]
            self._check_trapped(stage, me.vertex)
        nxt.plan_ms = (time.perf_counter() - t0) * 1000.0
        if self.pending is not None and self.pending[0] < msg.tick:
            self.due = self.pending
        self.pending = (msg.tick, nxt)
        c2 = time.thread_time()
        self.publish_status(nxt)  # the new action is held: say so before parking
        c3 = time.thread_time()
        if park is not None:  # only needed at the next scan; only this robot's spot
            nxt.park = park_spots(self.model, stage, park, only=self.robot).get(self.robot)
        self.cpu.add(c1 - c0, c2 - c1 + time.thread_time() - c3, c3 - c2)
        if self.cfg.verbose:
            print(f"ACT stage={sid[0]}.{sid[1]} robot={self.robot} action={nxt.label} "
                  f"plan_ms={nxt.plan_ms:.3f}", flush=True)
        return True

    def _check_trapped(self, stage: StageInput, vertex: str) -> None:
        """Say once when no unexplored goal sector is reachable from this robot (closed
        doors, bodies): it waits while the others explore; the run ends when none can."""
        m = self.planner.model_for(stage)
        left = [m.index[g] for g in stage.goal if g not in stage.visited]
        trapped = bool(left) and all(m.dist[m.index[vertex], u] == INF for u in left)
        if trapped and not self.trapped and self.cfg.verbose:
            print(f"TRAPPED stage={stage.epoch}.{stage.stage} robot={self.robot} "
                  f"vertex={vertex}", flush=True)
        self.trapped = trapped

    def mark_stale(self, why: str) -> None:
        """The held stage may be gone (we hung past the lease, or worldsim restarted):
        stop the robot and act on nothing until a newer stage arrives (docs/faults.md)."""
        if self.ended or (self.held.stage is None and self.pending is None):
            return
        if self.stale is None:
            self.stale = self.newest
            self._restart_op = True
            if self.cfg.verbose:
                print(f"STALE stage={self.stale[0]}.{self.stale[1]} robot={self.robot} {why}",
                      flush=True)
        self.stale_since = time.monotonic()
        self.stop_robot()

    def check_stale(self, now: float) -> None:
        """No newer stage came within `stale_wait`: the coordinator never saw us go, so
        the held stage is still the current one; act on it again from where we are."""
        if self.stale is not None and now - self.stale_since > self.cfg.stale_wait:
            self.stale = None
            self._restart_op = False
            h = self.held
            if self.pending is None and h.stage is not None and not h.reported:
                self.controller.set_operator(h.vertex, h.action, self._pose, self._t,
                                             park=h.park, bodies=h.bodies)
            if self.cfg.verbose:
                print(f"UNSTALE stage={self.newest[0]}.{self.newest[1]} robot={self.robot}",
                      flush=True)

    @property
    def newest(self) -> tuple[int, int]:
        """The newest stage id this replica holds (planned, maybe not yet acted on)."""
        return self.pending[1].sid if self.pending else self.held.sid

    def _commit(self) -> None:
        """Act on the pending stage: switch operator unless the action carries on."""
        if self.pending is not None and self._t_scan > self.pending[0]:
            _, nxt = self.pending
            self.pending = self.due = None
        else:  # the overtaken stage's scan: act on it, the newer one stays pending
            _, nxt = self.due
            self.due = None
        if self.stale is not None and nxt.sid <= self.stale:
            # a stage that went stale was still pending (planned just before a freeze):
            # hold it, still; check_stale acts on it only if no newer stage comes
            self.held = nxt
            return
        h = self.held
        # a Wait never carries on: its parking spot (None: stand still) is the stage's
        carried = (nxt.action == h.action and nxt.vertex == h.vertex and not h.reported
                   and not self._restart_op and not nxt.action.is_wait)
        self._restart_op = False
        self.stale = None  # a stage newer than the stale one, acted on at a fresh scan
        self.held = nxt
        if not carried:
            self.controller.set_operator(nxt.vertex, nxt.action, self._pose, self._t,
                                         park=nxt.park, bodies=nxt.bodies)

    # ---- sensing and control -----------------------------------------------

    _pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _t: float = 0.0
    _t_scan: int = -1  # the tick of the scan being handled

    def vertex_id(self) -> str:
        return self.model.ids[self.vertex] if self.vertex is not None else ""

    def handle_scan(self, scan: Scan) -> bool:
        """Step the controller on a scan; False when the answer is withheld (an event was
        just reported: the robot stops and the world waits for the next stage)."""
        self._pose, self._t = (scan.x, scan.y, scan.theta), scan.t
        if scan.ended:  # worldsim saw the run's end (we missed the End: frozen, late)
            self.finish(scan.ended, "worldsim")
            self._send_cmd(scan.tick, 0.0, 0.0)
            return True
        v = self.model.index.get(scan.vertex)
        if v is None:
            self.drops.drop("scan-vertex")
            self._send_cmd(scan.tick, 0.0, 0.0)
            return True
        if scan.tick + 1 < self.last_tick:  # the clock went back: a restarted worldsim
            self.mark_stale(f"world restarted (tick {self.last_tick} -> {scan.tick})")
        prev, self.vertex = self.vertex, v
        if not self.model.is_door(v) and self.model.ids[v] in self.world.goal:
            self.visited.add(self.model.ids[v])
        self._odometry(Point(scan.x, scan.y))
        self._t_scan = scan.tick
        if (self.pending is not None and scan.tick > self.pending[0]) or \
                (self.due is not None and scan.tick > self.due[0]):
            self._commit()
        if self.stale is not None:
            self._send_cmd(scan.tick, 0.0, 0.0)
            return True
        h = self.held
        if h.stage is None:
            self._send_cmd(scan.tick, 0.0, 0.0)
            return True
        cmd = self.controller.step(scan.t, self._pose, scan.ranges, v)
        fresh = not h.reported
        if fresh:
            if cmd.state == "done":
                self._event("done", scan)
            elif cmd.state == "failed":
                self._event("failed", scan, cmd.reason, cmd.door)
            elif prev is not None and v != prev and v != self.model.result(h.vertex, h.action):
                self._event("vertex", scan, f"{self.model.ids[prev]}->{self.model.ids[v]}")
        if fresh and h.reported and self.pending is None:
            self.body.hold(scan.tick, *max(self.newest, (0, 0)))
            return False
        vel, omega = (0.0, 0.0) if h.reported or self.ended else (cmd.vel, cmd.omega)
        self._send_cmd(scan.tick, vel, omega)
        return True

    def on_coordinator_token(self, key: str, put: bool, now: float) -> None:
        """The coordinator's liveliness token came or went; one without the coordinator's
        proof is forged (dropped, counted on its PUT) and keeps no dead coordinator alive."""
        who = keys.parse_alive_proof(key)
        if who is None or who[0] != "coordinator" or who[1] is not None or \
                not self.keys.check_token(keys.alive(self.team, "coordinator"), who[2],
                                          "coordinator"):
            if put:
                self.drops.drop("alive:forged")
            return
        if put:
            self._coordinator.put("", key, token_nonce(who[2]), now)
        else:
            self._coordinator.delete("", key)
        self.coordinator_alive = "" in self._coordinator

    def on_coordinator_beat(self, payload: bytes, now: float) -> None:
        """The coordinator's presence beat (tag checked by the loop)."""
        try:
            beat = decode(payload, Beat)
        except DecodeError:
            self.drops.drop("beat")
            return
        got = self._coordinator.beat("", beat.token, beat.seq, now)
        if got.startswith("beat_"):
            self.drops.drop(f"{got}:coordinator")
        elif got == "back":
            print(f"BACK coordinator: beating again (agent-{self.robot})", flush=True)
        self.coordinator_alive = "" in self._coordinator

    def check_coordinator(self, now: float) -> bool:
        """Whether the coordinator has just gone silent (its token may be someone's copy)."""
        if not self._coordinator.expire(now):
            return False
        print(f"SILENT coordinator: its token lives, its beats stopped "
              f"{self._coordinator.lease:.1f} s ago (agent-{self.robot})", flush=True)
        self.coordinator_alive = False
        return True

    def answer_stopped(self, scan: Scan) -> None:
        self._send_cmd(scan.tick, 0.0, 0.0)

    def must_wait(self, scan: Scan) -> tuple[int, int] | None:
        """The stage id this scan must wait for before it is answered, if any.

        A scan announcing a newer stage waits for it; so does the scan on which this
        robot reported an event (the world stays at that tick until the new stage exists).
        """
        if not self.coordinator_alive or scan.ended:
            return None  # nobody to send it: hold the last stage, stopped at its target
        need = (scan.epoch, scan.stage)
        if self.held.reported and self.pending is None:
            need = max(need, (self.held.sid[0], self.held.sid[1] + 1))
        return need if need > self.newest else None

    def _odometry(self, p: Point) -> None:
        o = self.odo
        if o.last is not None:
            d = math.hypot(p[0] - o.last[0], p[1] - o.last[1])
            if d < 1.0:  # a jump means a restarted world, not travel
                o.distance += d
                e = self.model.edges.get((self.held.vertex, self.held.action.target))
                o.energy += d * (e.factor if e is not None else 1.0)
        o.last = p

    def _send_cmd(self, tick: int, vel: float, omega: float) -> None:
        e, s = max(self.newest, (0, 0))
        self.last_tick = tick
        self.body.command(tick, vel, omega, e, s)

    def _event(self, kind: str, scan: Scan, reason: str = "", door: str = "") -> None:
        h = self.held
        h.reported = True
        target = "" if h.action.is_wait else self.model.ids[h.action.target]
        self._put(self.pub_event, encode(Event(str(self.robot), self.robot, h.sid[0], h.sid[1],
                                               kind, scan.vertex, qpos(scan.x), qpos(scan.y),
                                               reason, door, scan.tick, target)), _TO_TEAM)
        if self.cfg.verbose:
            print(f"EVENT stage={h.sid[0]}.{h.sid[1]} robot={self.robot} {kind} "
                  f"vertex={scan.vertex} {reason}".rstrip(), flush=True)

    def publish_status(self, h: _Held | None = None) -> None:
        h = h or (self.pending[1] if self.pending else self.held)
        st = Status(str(self.robot), self.robot, max(h.sid[0], 0), max(h.sid[1], 0),
                    self.vertex_id(), h.label, h.stage.digest() if h.stage else "", h.solution,
                    tuple(sorted(self.visited)),
                    "ended" if self.ended else "trapped" if self.trapped else "run",
                    self.odo.distance, self.odo.energy, h.plan_ms, h.route,
                    "" if h.action.is_wait else f"{h.action.op} {self.model.ids[h.action.target]}")
        self._put(self.pub_status, encode(st), _TO_TEAM)
        with self._lock:
            self._snapshot = {"robot": self.robot, "epoch": st.epoch, "stage": st.stage,
                              "vertex": st.vertex, "action": st.action,
                              "input_digest": st.input_digest,
                              "solution_digest": st.solution_digest, "visited": list(st.visited),
                              "distance": st.distance, "energy": st.energy,
                              "drops": self.drops.snapshot(), "mode": st.mode}

    def handle_end(self, payload: bytes) -> None:
        try:
            end = decode(payload, End)
            if end.sender != "coordinator":
                raise DecodeError("end not sent by the coordinator")
        except DecodeError:
            self.drops.drop("end")
            return
        self.visited |= set(end.visited)
        self.finish(end.status, "coordinator")

    def finish(self, status: str, source: str) -> None:
        """The run is over: stop, say so once and leave the loop."""
        if self.ended:
            return
        self.ended = True
        self.stop_robot()
        self.publish_status()
        print(f"END robot={self.robot} status={status}"
              + (f" (from {source})" if source != "coordinator" else ""), flush=True)

    def stop_robot(self) -> None:
        self.body.command(self.last_tick, 0.0, 0.0, *max(self.newest, (0, 0)))

    def _put(self, pub, payload: bytes, to: tuple[str, ...]) -> None:
        """Publish, tagged for its readers (shared.wire.auth)."""
        pub.put(payload, attachment=self.keys.tag(str(pub.key_expr), payload, to))

    def snapshot(self) -> bytes:
        with self._lock:
            return msgpack.packb({**self._snapshot, "drops": self.drops.snapshot(),
                                  "cpu": self.cpu.snapshot()})


def run_agent(cfg: AgentConfig, world: World, stop: threading.Event) -> int:
    """Run until `stop` is set or the coordinator ends the run; return the exit status."""
    with team_session(cfg.zenoh, "agent", cfg.robot) as session:
        agent = Agent(cfg, world, session)
        inbox = Inbox(drops=agent.drops)  # overflows show in the agent's drop counts
        token, nonce = _declare(session, agent, cfg, inbox)
        beater = Beater(session, keys.beat(cfg.zenoh.team, "agent", cfg.robot), cfg.keys,
                        str(cfg.robot), nonce, ("coordinator", "worldsim"))
        from shared.wire.runtime import announce_ready
        announce_ready("agent", robot=cfg.robot, team=cfg.zenoh.team)
        # a process frozen for 3/4 of the lease (SIGSTOP, a hung host) may have been
        # dropped by the others (they drop it a lease after its last keep-alive, sent every
        # lease/4), so the stage it holds is not to be trusted; a shorter gap is load, and
        # acting on it would make a loaded machine change the run
        watch = _Watch((cfg.zenoh.lease_ms or DEFAULT_LEASE_MS) * 0.75 / 1000.0, stop)
        loop = _Loop(agent, cfg, inbox, watch)
        try:
            while not stop.is_set() and not agent.ended:
                loop.step()
        finally:
            agent.stop_robot()
            agent.body.close()
            beater.close()
            token.undeclare()
            print(f"DROPS agent-{cfg.robot} {json.dumps(agent.drops.snapshot(), sort_keys=True)}",
                  flush=True)
    return 0


def _declare(session, agent: Agent, cfg: AgentConfig, inbox: Inbox):
    """Subscribe the agent's inputs into `inbox`, serve its state; its liveliness token."""
    team, rid = cfg.zenoh.team, cfg.robot
    agent.body.declare(inbox)
    session.declare_subscriber(keys.stage(team), inbox.sink(_STAGE))
    session.declare_subscriber(keys.end(team), inbox.sink(_END))
    session.liveliness().declare_subscriber(keys.alive_any(team, "coordinator"),
                                            inbox.sink(_COORD), history=True)
    session.declare_subscriber(keys.beat(team, "coordinator"), inbox.sink(_BEAT))
    state_key = keys.agent_state(team, rid)

    def on_query(q) -> None:
        body = agent.snapshot()
        q.reply(state_key, body, attachment=cfg.keys.tag(state_key, body, _TO_TEAM))

    session.declare_queryable(state_key, on_query)
    agent.publish_status()
    bare = keys.alive(team, "agent", rid)
    proof = cfg.keys.token_proof(bare, ("coordinator", "worldsim"))
    return session.liveliness().declare_token(keys.alive(team, "agent", rid, proof)), \
        token_nonce(proof)


class _Loop:
    """The agent's single loop: drain the inbox, plan the newest stage, answer the scan.

    Every scan of this robot gets exactly one command (lockstep): `waiting` is the newest
    unanswered scan; it waits for the stage it announces, and after an event the answer
    is withheld until the next stage exists (docs/protocol.md)."""

    def __init__(self, agent: Agent, cfg: AgentConfig, inbox: Inbox, watch: "_Watch"):
        self.agent, self.cfg, self.inbox, self.watch = agent, cfg, inbox, watch
        self.waiting: Scan | None = None
        self.withheld = False
        self.since = 0.0

    def step(self) -> None:
        agent = self.agent
        self.inbox.wait(0.05)
        self._check_frozen()
        agent.check_stale(time.monotonic())
        stages: list[bytes] = []
        for kind, sample in self.inbox.drain():
            self._take(kind, sample, stages)
        if agent.check_coordinator(time.monotonic()):  # after the beats waiting in the inbox
            agent.body.team(False)
        if stages:
            _newest_stage(agent, stages)
        self._check_frozen()  # also mid-iteration, before acting
        if self.waiting is not None:
            self._answer()

    def _check_frozen(self) -> None:
        frozen = self.watch.frozen()
        if frozen:
            self.agent.mark_stale(f"process frozen {frozen:.1f} s")
            self.waiting, self.withheld = None, False

    def _take(self, kind: str, sample, stages: list[bytes]) -> None:
        agent = self.agent
        if kind in _FROM and not self.cfg.keys.check(sample, _FROM[kind]):
            agent.drops.drop(f"auth:{kind}")  # not the team's, or not its role's
            return
        payload = sample.payload.to_bytes()
        if kind == _STAGE:
            stages.append(payload)  # only the newest of a burst is planned
            return
        if stages:
            _newest_stage(agent, stages)
        if kind == _COORD:
            agent.on_coordinator_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT,
                                       time.monotonic())
            agent.body.team(agent.coordinator_alive)
        elif kind == _BEAT:
            was = agent.coordinator_alive
            agent.on_coordinator_beat(payload, time.monotonic())
            if agent.coordinator_alive != was:
                agent.body.team(agent.coordinator_alive)
        elif kind == _END:
            agent.handle_end(payload)
        else:
            scan = agent.body.take(kind, sample)
            if scan is not None:
                self._take_scan(scan)

    def _take_scan(self, scan: Scan) -> None:
        if self.waiting is None:
            self.since = time.monotonic()
        elif self.withheld:  # the world moved on without us (grace): answer anew
            self.withheld = False
        self.waiting = scan  # a newer tick supersedes one left unanswered

    def _answer(self) -> None:
        agent, scan = self.agent, self.waiting
        if agent.must_wait(scan) and time.monotonic() - self.since < self.cfg.stage_wait:
            return
        if self.withheld:
            agent.answer_stopped(scan)
            self.withheld, self.waiting = False, None
        elif agent.handle_scan(scan):
            self.waiting = None
        else:
            self.withheld, self.since = True, time.monotonic()


def _check_stage(stage: StageInput, world: World) -> None:
    """A stage's members and bodies are world robots, each once; its game and energy are
    ones the planners know (DecodeError otherwise)."""
    from shared.core.game import GAMES
    from shared.core.model import ENERGY_MODES

    ids = {r.id for r in world.robots}
    members = [m.robot for m in stage.members]
    if not members or len(set(members)) != len(members) or not set(members) <= ids:
        raise DecodeError("stage members are not distinct world robots")
    if not {b.robot for b in stage.bodies} <= ids:
        raise DecodeError("stage bodies are not world robots")
    if stage.energy not in ENERGY_MODES or stage.game not in GAMES:
        raise DecodeError(f"stage energy {stage.energy!r} / game {stage.game!r} unknown")


def _newest_stage(agent: Agent, payloads: list[bytes]) -> None:
    """Plan the newest valid stage of a burst (e.g. those buffered while this process was
    frozen), and the one before it first: it may be of an earlier tick, to act on at the
    scan after that tick (Agent.due). The older ones are superseded and counted, never
    planned or published."""
    if len(payloads) > 1:
        agent.handle_stage(payloads[-2])
    for i in range(len(payloads) - 1, -1, -1):
        if agent.handle_stage(payloads[i]):
            if i > 1:
                agent.drops.drop("stage-superseded")
            break
    payloads.clear()


class _Watch:
    """A heartbeat thread that notices the whole process was frozen (all threads stop
    on SIGSTOP, so the beat has a gap): `frozen()` returns the gap once, else 0.

    On SIGCONT both threads wake at once; the lock makes the beat thread's update and
    the loop's read one step each, so the gap is neither lost nor reported twice."""

    def __init__(self, limit: float, stop: threading.Event, period: float = 0.02):
        self.limit, self.period, self.stop = limit, period, stop
        self.beat = time.monotonic()
        self.gap = 0.0
        self._lock = threading.Lock()
        threading.Thread(target=self._run, name="agent-watch", daemon=True).start()

    def _run(self) -> None:
        while not self.stop.wait(self.period):
            self._tick()

    def _tick(self) -> None:
        """Take a beat; keep the gap since the last one when it exceeds the limit."""
        with self._lock:
            now = time.monotonic()
            gap = now - self.beat
            self.beat = now
            if gap > self.limit:
                self.gap = max(self.gap, gap)

    def frozen(self) -> float:
        self._tick()  # the beat thread may not have run since the freeze yet
        with self._lock:
            gap, self.gap = self.gap, 0.0
        return gap
