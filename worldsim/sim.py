"""The worldsim process: an `Engine` on Zenoh, driven by one loop that owns the clock.

Per control tick T it publishes, for every robot, `Pose` and `Scan` of tick T (the
scan carries the newest (epoch, stage) of the accepted cmds, i.e. those for tick T-1).
It takes `Cmd`s on `keys.all_cmds`, `Control`s on `keys.all_control` (door, pause,
resume), publishes a `DoorState` for every door at start and on every change, holds
the liveliness token `alive/worldsim`, watches `alive/agent/<id>` tokens, and
answers `keys.world_state` with msgpack of `Engine.state` plus process facts.

Time: lockstep (default) simulates tick T+1 once every robot with a live agent has
sent its Cmd for tick T, or `grace_ms` of wall time after tick T was published (long by
default: a slow agent on a loaded machine is waited for, so load never changes a run; a
hung one leaves the live set when its lease ends);
robots without a live agent are not waited for, and while no agent is live at all
the clock is paced at `idle_rtf` times real time (0: as fast as it can). Paced (`rtf` > 0) simulates at rtf
times real time; `rtf` = 0 runs as fast as it can. Both modes stop when the stop
event is set, and close every Zenoh entity and the session.

Every Zenoh entity uses a channel; the loop drains them, no logic runs in callbacks.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from dataclasses import dataclass, field

import msgpack
import zenoh

from shared.wire import keys
from shared.wire.auth import Keyring, Presence, agent_role, token_nonce
from shared.wire.messages import (Beat, Cmd, Control, DecodeError, DoorState, End, Held, decode,
                                  encode)
from shared.wire.runtime import announce_ready, beat_lease, team_session
from shared.wire.transport import Inbox, ZenohArgs, open_session
from shared.core.world import World
from worldsim.engine import SENDER, Engine, EngineConfig

__all__ = ["SimConfig", "run_sim"]

_POLL = 0.0002  # seconds between polls while waiting for agents


@dataclass(frozen=True, slots=True)
class SimConfig:
    """How the process runs: engine, clock mode and Zenoh."""

    engine: EngineConfig = EngineConfig()
    zenoh: ZenohArgs = ZenohArgs()
    rtf: float = 0.0  # paced mode only (engine.lockstep False): 0 = unpaced
    grace_ms: float = 10000.0
    idle_rtf: float = 1.0  # lockstep with no live agent: pace at this factor (0 = unpaced)
    duration: float = 0.0  # simulated seconds, 0 = run until stopped
    extra_state: dict = field(default_factory=dict)
    keys: Keyring = field(default_factory=Keyring.none)  # shared.wire.auth
    # --ros2: every robot a ROS 2 robot over rmw_zenoh (worldsim.ros2), on a router session
    ros2: bool = False
    ros_listen: tuple[str, ...] = ()
    ros_domain: int = 0


class _Process:
    def __init__(self, world: World, cfg: SimConfig, session: zenoh.Session):
        self.cfg = cfg
        self.team = cfg.zenoh.team
        self.engine = Engine(world, cfg.engine)
        self.s = session
        self.live: set[int] = set()
        self.paused = False
        self.late: dict[int, int] = {}
        self.keys = cfg.keys
        self._agents = Presence(beat_lease(cfg.zenoh.lease_ms), bound=cfg.keys.enabled)
        self.ros = None  # worldsim.ros2.RosRobots with --ros2
        bp = dict(encoding="application/msgpack", congestion_control=zenoh.CongestionControl.BLOCK)
        self.pose_pub = {r: session.declare_publisher(keys.pose(self.team, r), **bp)
                         for r in self.engine.robot_ids}
        self.scan_pub = {r: session.declare_publisher(keys.scan(self.team, r), **bp)
                         for r in self.engine.robot_ids}
        self.door_pub = {d.id: session.declare_publisher(keys.door(self.team, d.id), **bp)
                         for d in world.doors}
        self.held_pub = session.declare_publisher(keys.held(self.team), express=True, **bp)
        self.holds: set[int] = set()  # robots holding the current tick (Cmd.hold)
        self.held_sent = -1  # the last tick a Held went out for
        # bounded inboxes: a flood drops the oldest samples, counted (drops); a zenoh
        # FifoChannel would block Zenoh's own threads when full, a RingChannel not count
        d = self.engine.drops
        self.cmds, self.controls, self.ends = Inbox(4096, d), Inbox(256, d), Inbox(16, d)
        self.alive_in, self.queries, self.beats = Inbox(256, d), Inbox(64, d), Inbox(1024, d)
        self._subs = [
            session.declare_subscriber(keys.all_cmds(self.team), self.cmds.sink("cmd")),
            session.declare_subscriber(keys.all_control(self.team), self.controls.sink("control")),
            session.declare_subscriber(keys.end(self.team), self.ends.sink("end")),
            session.liveliness().declare_subscriber(keys.all_alive(self.team),
                                                    self.alive_in.sink("alive"), history=True),
            session.declare_queryable(keys.world_state(self.team), self.queries.sink("query")),
            session.declare_subscriber(keys.all_agent_beats(self.team), self.beats.sink("beat"))]
        bare = keys.alive(self.team, SENDER)
        self.token = session.liveliness().declare_token(
            keys.alive(self.team, SENDER, None, self.keys.token_proof(bare, ["coordinator"])))

    def close(self) -> None:
        for ent in (self.token, *self._subs, self.held_pub,
                    *self.door_pub.values(), *self.scan_pub.values(), *self.pose_pub.values()):
            with contextlib.suppress(Exception):
                ent.undeclare()

    # ---- inputs -----------------------------------------------------------------

    def drain(self) -> None:
        """Take every pending liveliness change, control, cmd and query."""
        eng = self.engine
        while (s := self.alive_in.try_recv()) is not None:
            who = keys.parse_alive_proof(str(s.key_expr))
            if who is None or who[0] != "agent" or who[1] is None or not who[1].isdigit():
                continue
            rid = int(who[1])
            if rid not in eng.robots:
                continue
            if not self._token_ok(who[1], who[2], s.kind == zenoh.SampleKind.PUT):
                continue
            if s.kind == zenoh.SampleKind.PUT:
                if self._agents.put(who[1], str(s.key_expr), token_nonce(who[2]),
                                    time.monotonic()) and rid not in self.live:
                    self._join(rid)
            elif self._agents.delete(who[1], str(s.key_expr)):
                self.live.discard(rid)
        while (s := self.beats.try_recv()) is not None:
            self.on_beat(s)
        for ident in self._agents.expire(time.monotonic()):
            # its token lives (someone's copy?), its beats stopped: wait for it no longer
            self.live.discard(int(ident))
        while (s := self.controls.try_recv()) is not None:
            self.on_control(s)
        while (s := self.ends.try_recv()) is not None:
            self.on_end(s)
        if self.ros is not None:
            self.ros.drain()
        while (s := self.cmds.try_recv()) is not None:
            r = keys.parse_robot(str(s.key_expr))
            if r is None or not self.keys.check(s, agent_role(r)):
                eng.drops.drop("cmd:auth")
                continue
            try:
                cmd = decode(s.payload.to_bytes(), Cmd)
            except DecodeError:
                eng.drops.drop("cmd:malformed")
                continue
            if cmd.hold:
                if r == cmd.robot and r in eng.robots and cmd.tick == eng.tick:
                    self.holds.add(r)
                else:
                    eng.drops.drop("hold:stale")
                continue
            why = eng.accept(keys.parse_robot(str(s.key_expr)), cmd)
            if why is not None:
                eng.drops.drop(why)
        while (q := self.queries.try_recv()) is not None:
            with q:
                k = keys.world_state(self.team)
                body = msgpack.packb(self.state(), use_bin_type=True)
                q.reply(k, body, encoding="application/msgpack",
                        attachment=self.keys.tag(k, body, ["coordinator", "observer"]))

    def _join(self, rid: int) -> None:
        self.live.add(rid)
        # a joining agent gets the doors and its robot's current tick at once
        for d in self.engine.world.doors:
            self.publish_door(d.id)
        self.publish_robot(rid)

    def on_beat(self, s: zenoh.Sample) -> None:
        """An agent's presence beat; one that brings a silent agent back is waited for again."""
        rid = keys.parse_robot(str(s.key_expr))
        drops = self.engine.drops
        if rid is None or rid not in self.engine.robots:
            drops.drop("beat:unknown")
            return
        if not self.keys.check(s, agent_role(rid)):
            drops.drop("beat:auth")
            return
        try:
            beat = decode(s.payload.to_bytes(), Beat)
        except DecodeError:
            drops.drop("beat")
            return
        got = self._agents.beat(str(rid), beat.token, beat.seq, time.monotonic())
        if got.startswith("beat_"):
            drops.drop(got)
        elif got == "back" and rid not in self.live:
            self._join(rid)

    def _token_ok(self, ident: str, proof: str | None, put: bool) -> bool:
        """An agent's token carries its proof for us (counted on its PUT when not)."""
        bare = keys.alive(self.team, "agent", ident)
        if self.keys.check_token(bare, proof, agent_role(ident)) and \
                (proof is None) != self.keys.enabled:
            return True
        if put:
            self.engine.drops.drop("alive:forged")
        return False

    def on_end(self, s: zenoh.Sample) -> None:
        """Latch the run's end: every later scan carries it, so an agent that missed the
        End (frozen, late) learns it from its next scan."""
        if not self.keys.check(s, "coordinator"):
            self.engine.drops.drop("end:auth")
            return
        try:
            end = decode(s.payload.to_bytes(), End)
            if end.sender != "coordinator":
                raise DecodeError("end not sent by the coordinator")
        except DecodeError:
            self.engine.drops.drop("end:malformed")
            return
        self.engine.ended, self.engine.ended_at = end.status, (end.epoch, end.stage)

    def on_control(self, s: zenoh.Sample) -> None:
        if not self.keys.check(s, "operator"):  # control verbs only from an operator
            self.engine.drops.drop("control:auth")
            return
        try:
            c = decode(s.payload.to_bytes(), Control)
        except DecodeError:
            self.engine.drops.drop("control:malformed")
            return
        if c.verb == "pause":
            self.paused = True
        elif c.verb == "resume":
            self.paused = False
        elif c.verb == "door":
            try:
                changed = self.engine.set_door(c.door, c.open)
            except KeyError:
                self.engine.drops.drop("control:unknown-door")
                return
            if changed:
                self.publish_door(c.door)

    def state(self) -> dict:
        st = self.engine.state(self.live)
        st.update(mode="lockstep" if self.cfg.engine.lockstep else "paced", rtf=self.cfg.rtf,
                  holds=self.announces_holds,
                  paused=self.paused, live=sorted(self.live), late={str(k): v for k, v in self.late.items()},
                  **self.cfg.extra_state)
        return st

    # ---- outputs ----------------------------------------------------------------

    def publish_door(self, door_id: str) -> None:
        msg = encode(DoorState(sender=SENDER, door=door_id,
                               open=self.engine.physics.door_open(door_id), t=self.engine.t))
        self.door_pub[door_id].put(msg, attachment=self.keys.tag(
            keys.door(self.team, door_id), msg, ("coordinator", "observer")))

    def publish_robot(self, rid: int, clock: bool = True) -> None:
        """The robot's pose for the team and its sensors for its agent: the team Scan,
        or with --ros2 its LaserScan and Odometry (its Clock first on a join)."""
        pose = encode(self.engine.pose_msg(rid))
        self.pose_pub[rid].put(pose, attachment=self.keys.tag(
            keys.pose(self.team, rid), pose, ("coordinator", "observer")))
        if self.ros is not None:
            if clock:
                self.ros.publish_robot(rid, clock=True)
            return
        scan = encode(self.engine.scan_msg(rid))
        self.scan_pub[rid].put(scan, attachment=self.keys.tag(
            keys.scan(self.team, rid), scan, (agent_role(rid),)))

    @property
    def announces_holds(self) -> bool:
        """Whether this world says who holds a tick (`Held`): in lockstep with the team's own
        bodies (ROS 2 bodies send no holds, and a paced world does not wait for anyone)."""
        return self.cfg.engine.lockstep and self.ros is None

    def publish_held(self, missing: set[int]) -> None:
        """Every live agent but those holding the current tick has answered it: say who
        holds it, once a tick (the coordinator then has every event of the tick)."""
        tick = self.engine.tick
        if not missing or self.held_sent == tick or not missing <= self.holds \
                or not self.announces_holds:
            return
        self.held_sent = tick
        msg = encode(Held(SENDER, tick, tuple(sorted(missing))))
        self.held_pub.put(msg, attachment=self.keys.tag(keys.held(self.team), msg,
                                                        ("coordinator", "observer")))

    def publish_tick(self) -> None:
        if self.ros is not None:  # the agents' sensors first: they are the critical path
            self.ros.publish_tick()
        for rid in self.engine.robot_ids:
            self.publish_robot(rid, clock=False)

    # ---- the loop ---------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        eng, cfg = self.engine, self.cfg
        lockstep = cfg.engine.lockstep
        grace = cfg.grace_ms / 1000.0
        end_tick = round(cfg.duration * cfg.engine.tick_hz) if cfg.duration > 0 else None
        for d in eng.world.doors:
            self.publish_door(d.id)
        self.drain()
        self.publish_tick()
        published = time.monotonic()
        anchor_wall, anchor_tick = published, eng.tick
        was_paused = False
        while not stop.is_set():
            self.drain()
            if end_tick is not None and eng.tick >= end_tick:
                break
            if self.paused:
                was_paused = True
                if lockstep and self.live:  # the tick does not move, its answers still come
                    self.publish_held(eng.waiting_for(self.live))
                stop.wait(0.005)
                continue
            now = time.monotonic()
            if was_paused:
                was_paused = False
                anchor_wall, anchor_tick = now, eng.tick
                published = now
            rtf = cfg.rtf
            if lockstep and self.live:
                missing = eng.waiting_for(self.live)
                if missing:
                    self.publish_held(missing)
                    if now - published < grace:
                        stop.wait(_POLL)
                        continue
                    for r in missing:
                        self.late[r] = self.late.get(r, 0) + 1
                anchor_wall, anchor_tick = now, eng.tick + 1
                rtf = 0.0
            elif lockstep:
                rtf = cfg.idle_rtf
            if rtf > 0:
                due = anchor_wall + (eng.tick + 1 - anchor_tick) * eng.tick_dt / rtf
                if now < due:
                    stop.wait(min(due - now, 0.005))
                    continue
                if now - due > 1.0:  # fell behind (or just became idle): do not race to catch up
                    anchor_wall, anchor_tick = now, eng.tick + 1
            eng.advance()
            self.holds = set()
            self.publish_tick()
            published = time.monotonic()


def run_sim(world: World, cfg: SimConfig, stop: threading.Event) -> int:
    """Run worldsim until `stop` is set (or `duration` is simulated); return 0."""
    with team_session(cfg.zenoh, "worldsim") as session, contextlib.ExitStack() as stack:
        proc = _Process(world, cfg, session)
        if cfg.ros2:
            _attach_ros(proc, cfg, stack)
        try:
            e = proc.engine
            announce_ready(SENDER, team=cfg.zenoh.team, world=world.name, seed=cfg.engine.seed,
                           robots=",".join(map(str, e.robot_ids)),
                           mode="lockstep" if cfg.engine.lockstep else f"rtf={cfg.rtf:g}",
                           zid=str(session.zid()))
            proc.run(stop)
        finally:
            if proc.ros is not None:
                proc.ros.close()
            proc.close()
            print(f"DROPS worldsim {json.dumps(proc.engine.drops.snapshot(), sort_keys=True)}",
                  flush=True)
    return 0


def _attach_ros(proc: _Process, cfg: SimConfig, stack: contextlib.ExitStack) -> None:
    """--ros2: the robots' router session (ROS tools and agents connect as clients)."""
    from worldsim.ros2 import RosRobots

    ros = stack.enter_context(open_session(ZenohArgs(
        team=cfg.zenoh.team, mode="router", listen=cfg.ros_listen or ("tcp/127.0.0.1:7447",),
        lease_ms=cfg.zenoh.lease_ms)))
    proc.ros = RosRobots(proc, ros, cfg.ros_domain)
