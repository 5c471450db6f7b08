"""The coordinator's Zenoh adapter: channels in, `CoordinatorState` in the middle, stages out.

One loop thread drains every channel (liveliness, poses, events, statuses, state
queries); no logic runs in Zenoh callbacks. Each stage the state machine emits is
appended to the stage log (fsync) and only then published. The loop waits on the stop
event, so SIGINT/SIGTERM end it within a few milliseconds; the session (and with it the
liveliness token) is closed on every path.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import msgpack

from shared.wire.auth import Keyring, Presence, Tokens, agent_role, token_nonce
from shared.wire.stagelog import StageLog
from coordinator.state import SENDER, START_WAIT, CoordinatorState, NewStage, Report, RunEnd
from shared.wire import keys
from shared.wire.messages import (Beat, DecodeError, DropCounter, Event, Held, Pose, Stage, Status,
                                  decode, encode)
from shared.wire.runtime import Beater, announce_ready, beat_lease, team_session
from shared.wire.transport import Inbox, ZenohArgs
from shared.core.world import World

__all__ = ["CoordinatorConfig", "Coordinator", "run"]

_IDLE_WAIT = 0.005  # s between drains when nothing arrived
_END_LINGER = 0.3  # s to let the End sample leave before the session closes
_WORLD = 0  # the key of worldsim's state query among the pending queries (robot ids are >= 1)


@dataclass(frozen=True, slots=True)
class CoordinatorConfig:
    """Everything `run` needs, parsed from the command line."""

    world: World
    zenoh: ZenohArgs
    log: Path
    summary: Path
    robots: int | None = None
    settle: float = 0.5  # s after a restart before the first stage may form
    start_wait: float = START_WAIT  # s the first stage waits for every expected robot
    query_timeout: float = 1.0  # s to wait for agents' and worldsim's state replies at a start
    game: str = "team"
    energy: str = "physical"
    planner: str = "game"
    keys: Keyring = field(default_factory=Keyring.none)  # shared.wire.auth


@dataclass
class _Run:
    wall0: float = field(default_factory=time.monotonic)
    last_stage_msg: bytes | None = None
    last_end_msg: bytes | None = None
    agent_replies: dict[int, dict] = field(default_factory=dict)


class Coordinator:
    """One coordinator process's life: open, declare, loop, end or stop, close."""

    def __init__(self, cfg: CoordinatorConfig, stop: threading.Event,
                 out: Callable[[str], None] | None = None):
        self.cfg = cfg
        self.stop = stop
        self.out = out or (lambda s: print(s, flush=True))
        self.team = cfg.zenoh.team
        self.drops = DropCounter()
        self.keys = cfg.keys
        robots = [r.id for r in cfg.world.robots]
        # who reads what (each gets its own tag: shared.wire.auth)
        self._stage_readers = [agent_role(r) for r in robots] + ["observer"]
        self._end_readers = self._stage_readers + ["worldsim"]
        self._agents = Presence(beat_lease(cfg.zenoh.lease_ms), bound=cfg.keys.enabled)
        self._worldsim = Tokens()
        self.run_info = _Run()
        self._queried: set[int] = set()  # whom the restart recovery asked (_WORLD: worldsim)
        self._claims: dict[int, list[str]] = {}  # agents' visited sets, not merged yet
        self._entered: set[str] | None = None  # sectors worldsim saw entered, once it answers
        self.log = StageLog(cfg.log)
        rp = self.log.replayed
        for w in rp.warnings:
            print(f"coordinator: warning: {w}", file=sys.stderr, flush=True)
        self.state = CoordinatorState.resume(
            cfg.world, self.team, cfg.robots, rp, time.monotonic(), settle=cfg.settle,
            start_wait=cfg.start_wait,
            game=cfg.game, energy=cfg.energy, planner=cfg.planner)
        self.restart = self.state.restart
        if self.restart:  # the crashed run's stages count in this run's END line and summary
            before = _this_run(rp.records)
            self.state.stages_sent += len(before)
            self.state.reasons.update(r.get("reason", "?") for r in before)

    # ---- the loop -----------------------------------------------------------

    def run(self) -> int:
        import zenoh

        t = self.team
        try:
            with team_session(self.cfg.zenoh, "coordinator") as s:
                pub_kw = dict(express=True, reliability=zenoh.Reliability.RELIABLE,
                              congestion_control=zenoh.CongestionControl.BLOCK,
                              encoding="application/msgpack")
                self._stage_pub = s.declare_publisher(keys.stage(t), **pub_kw)
                self._end_pub = s.declare_publisher(keys.end(t), **pub_kw)
                # bounded inboxes: a flood drops the oldest samples, counted (drops); a
                # zenoh FifoChannel would block Zenoh's own threads when full instead
                alive = Inbox(1024, self.drops)
                s.liveliness().declare_subscriber(keys.all_alive(t), alive.sink("alive"),
                                                  history=True)
                poses = Inbox(4096, self.drops)
                s.declare_subscriber(keys.all_poses(t), poses.sink("pose"))
                # events decide the next stage: they wake the loop at once
                events = Inbox(1024, self.drops)
                s.declare_subscriber(keys.all_events(t), events.sink("event"))
                statuses = Inbox(1024, self.drops)
                s.declare_subscriber(keys.all_status(t), statuses.sink("status"))
                queries = Inbox(64, self.drops)
                s.declare_queryable(keys.state(t), queries.sink("query"))
                beats = Inbox(1024, self.drops)
                s.declare_subscriber(keys.all_agent_beats(t), beats.sink("beat"))
                # who holds a tick (lockstep): it completes a tick's events, at once
                s.declare_subscriber(keys.held(t), events.sink("held"))
                bare = keys.alive(t, SENDER)  # with a proof its readers check (auth)
                proof = self.keys.token_proof(bare, self._stage_readers)
                token = s.liveliness().declare_token(keys.alive(t, SENDER, None, proof))
                beater = Beater(s, keys.beat(t, SENDER), self.keys, SENDER, token_nonce(proof),
                                self._stage_readers)
                self._session = s
                self._pending: dict[int, tuple[object, float]] = {}
                self.state.release()  # held again while recovery queries are out
                announce_ready("coordinator", team=t, epoch=self.state.epoch,
                               next_stage=self.state.next_stage, restart=int(self.restart),
                               log=self.cfg.log)
                try:
                    return self._loop(alive, poses, events, statuses, queries, beats)
                finally:
                    beater.close()
                    token.undeclare()
        finally:
            self.log.close()
            self.out(f"DROPS coordinator {json.dumps(self.snapshot()['drops'], sort_keys=True)}")

    def _loop(self, alive, poses, events, statuses, queries, beats) -> int:
        st = self.state
        while not self.stop.is_set():
            busy = False
            now = time.monotonic()
            for smp in _drain(alive):
                busy = True
                self._emit(self._on_alive(smp, now))
            for smp in _drain(beats):
                self._emit(self._on_beat(smp, now))
            for ident in self._agents.expire(now):
                self.out(f"SILENT agent-{ident}: its token lives, its beats stopped "
                         f"{self._agents.lease:.1f} s ago; left the team")
                self._emit(st.on_leave(ident, now))
            for smp in _drain(poses):
                busy = True
                msg = self._decode(smp, Pose, "pose", "worldsim")
                if msg is not None:
                    self._emit(st.on_pose(msg, now, keys.parse_robot(str(smp.key_expr))))
            for kind, smp in events.drain():
                busy = True
                if kind == "held":
                    held = self._decode(smp, Held, "held", "worldsim")
                    if held is not None:
                        self._emit(st.on_held(held, now))
                    continue
                msg = self._decode(smp, Event, "event", _agent_of(smp))
                if msg is not None:
                    self._emit(st.on_event(msg, now, keys.parse_robot(str(smp.key_expr))))
            for smp in _drain(statuses):
                busy = True
                msg = self._decode(smp, Status, "status", _agent_of(smp))
                if msg is not None:
                    self._emit(st.on_status(msg, now, keys.parse_robot(str(smp.key_expr))))
            if self._pending:
                busy |= self._poll_agents(now)
            for q in _drain(queries):
                busy = True
                self._answer(q)
            self._emit(st.on_tick(time.monotonic()))
            if st.ended is not None:
                self._finish(st.ended)
                return 0
            if not busy:
                events.wait(_IDLE_WAIT)
        self._write_summary("stopped")
        self.out(f"STOP stages={st.stages_sent} visited={len(st.visited)}/{len(st.goal)}")
        return 0

    # ---- inputs -------------------------------------------------------------

    def _on_alive(self, smp, now: float):
        import zenoh

        key = str(smp.key_expr)
        parsed = keys.parse_alive_proof(key)
        if parsed is None:
            return []
        role, ident, proof = parsed
        put = smp.kind == zenoh.SampleKind.PUT
        if role == "agent" and ident is not None and self._token_ok(key, ident, proof, put):
            if not self._agents.put(ident, key, token_nonce(proof), now) if put else \
                    not self._agents.delete(ident, key):
                return []  # a restarted agent's new token, or its old one going
            if put:
                self._query_agent(ident, now)
            return self.state.on_join(ident, now) if put else self.state.on_leave(ident, now)
        if role == "worldsim" and self._token_ok(key, None, proof, put, "worldsim"):
            if not self._worldsim.put("", key) if put else \
                    not self._worldsim.delete("", key):
                return []
            if put:
                self._query_world(now)
            return self.state.on_worldsim(put, now)
        return []

    def _on_beat(self, smp, now: float):
        """An agent's presence beat; one that brings a silent agent back rejoins it."""
        robot = keys.parse_robot(str(smp.key_expr))
        msg = self._decode(smp, Beat, "beat", _agent_of(smp))
        if msg is None or robot is None:
            return []
        if msg.sender != str(robot):
            self.drops.drop("beat_sender")
            return []
        got = self._agents.beat(str(robot), msg.token, msg.seq, now)
        if got.startswith("beat_"):
            self.drops.drop(got)
        if got != "back":
            return []
        self.out(f"BACK agent-{robot}: beating again")
        self._query_agent(str(robot), now)
        return self.state.on_join(str(robot), now)

    def _token_ok(self, key: str, ident, proof, put: bool, role: str | None = None) -> bool:
        """An agent's token for an id the world does not have goes to the state (ignored
        and counted there); any other token must carry its role's proof (counted once, on
        its PUT, as alive_forged when it does not)."""
        if role is None and not (ident.isdigit() and int(ident) in self.state.world_ids
                                 and str(int(ident)) == ident):
            return True
        role = role or agent_role(ident)
        bare = keys.alive(self.team, "agent", ident) if ident is not None else \
            keys.alive(self.team, role)
        if self.keys.check_token(bare, proof, role) and (proof is None) != self.keys.enabled:
            return True
        if put:
            self.drops.drop("alive_forged")
        return False

    def _decode(self, smp, kind, what: str, sender: str | None = None):
        # an agent id the world does not have has no keys: the state drops it as unknown
        known = sender is not None and (sender in self.keys.rx or not sender.startswith("agent-"))
        if self.keys.enabled and known and not self.keys.check(smp, sender) or \
                self.keys.enabled and sender is None:
            self.drops.drop(f"auth:{what}")
            return None
        try:
            return decode(smp.payload.to_bytes(), kind)
        except DecodeError:
            self.drops.drop(f"{what}_decode")
            return None

    def _query_agent(self, ident: str, now: float) -> None:
        """Ask a joining agent for its state before the first stage forms: after a restart
        for its visited set, and on any start for the stage it holds (a coordinator that
        lost its log, with a pose source that sees no commands, e.g. the pose bridge of
        real robots, learns the team's epoch only from the agents)."""
        from zenoh.handlers import FifoChannel

        if not (self.state.current is None and ident.isdigit() and str(int(ident)) == ident):
            return
        r = int(ident)
        if r not in self.state.world_ids or r in self._queried:
            return
        self._queried.add(r)
        h = self._session.get(keys.agent_state(self.team, r), FifoChannel(16),
                              timeout=self.cfg.query_timeout)
        self._pending[r] = (h, now + self.cfg.query_timeout + 0.5)
        self.state.held = True

    def _query_world(self, now: float) -> None:
        """Before the first stage, ask worldsim which stage the agents' commands carry:
        if the stage log was lost, the new epoch must still be above it."""
        from zenoh.handlers import FifoChannel

        if self.state.current is not None or _WORLD in self._queried:
            return
        self._queried.add(_WORLD)
        h = self._session.get(keys.world_state(self.team), FifoChannel(4),
                              timeout=self.cfg.query_timeout)
        self._pending[_WORLD] = (h, now + self.cfg.query_timeout + 0.5)
        self.state.held = True

    def _on_world_reply(self, reply, now: float) -> None:
        ok = reply.ok
        if ok is None:
            return
        if not self.keys.check(ok, "worldsim"):  # a forged epoch could lock us out
            self.drops.drop("auth:world_state")
            return
        try:
            d = msgpack.unpackb(ok.payload.to_bytes(), raw=False)
            e, n = d["epoch"], d["stage"]
            entered = d.get("entered", [])
            if not isinstance(entered, list):
                raise TypeError("entered")
        except Exception:
            self.drops.drop("world_state_decode")
            return
        self._entered = {x for x in entered if isinstance(x, str)}
        self.state.holds = d.get("holds") is True  # this world says who holds a tick
        if _count(e) and _count(n) and self.state.adopt_epoch(e, n):
            self.restart = True
            self.out(f"EPOCH {self.state.epoch}: the team acts on stage {e}.{n}, "
                     f"which the stage log does not have; recovering from the agents")
            for r, v in self.state.robots.items():
                if v.alive:
                    self._query_agent(str(r), now)

    def _poll_agents(self, now: float) -> bool:
        import zenoh

        busy = False
        for r, (h, deadline) in list(self._pending.items()):
            while True:
                try:
                    reply = h.try_recv()
                except zenoh.ZError:  # the query is over
                    reply = None
                    deadline = 0.0
                if reply is None:
                    break
                busy = True
                if r == _WORLD:
                    self._on_world_reply(reply, now)
                else:
                    self._on_agent_reply(r, reply, now)
            if now > deadline:
                del self._pending[r]
        if not self._pending:
            self._merge_claims(now)
            self.state.release()
            if not self.state.restart:
                return busy
            self.out(f"RECOVER agents={sorted(self.run_info.agent_replies)} "
                     f"visited={len(self.state.visited)}/{len(self.state.goal)}")
        return busy

    def _on_agent_reply(self, r: int, reply, now: float) -> None:
        ok = reply.ok
        if ok is None:
            self.drops.drop("agent_state_error")
            return
        if not self.keys.check(ok, agent_role(r)):
            self.drops.drop("auth:agent_state")
            return
        try:
            d = msgpack.unpackb(ok.payload.to_bytes(), raw=False)
            visited = d["visited"]
            if not isinstance(visited, list):
                raise TypeError("visited")
        except Exception:  # any malformed reply: counted, never fatal
            self.drops.drop("agent_state_decode")
            return
        self.run_info.agent_replies[r] = {"epoch": d.get("epoch"), "stage": d.get("stage"),
                                          "visited": [v for v in visited if isinstance(v, str)]}
        e, n = d.get("epoch"), d.get("stage")
        if _count(e) and _count(n) and self.state.adopt_epoch(e, n):
            self.restart = True
            self.out(f"EPOCH {self.state.epoch}: agent {r} holds stage {e}.{n}, "
                     f"which the stage log does not have")
        self._claims[r] = self.run_info.agent_replies[r]["visited"]

    def _merge_claims(self, now: float) -> None:
        """Union the agents' visited sets into ours once the recovery queries are over:
        a claimed sector only where worldsim saw a robot enter it (claims without
        evidence are dropped and counted); claims as they are where no worldsim answered
        (robots whose only pose source is themselves: docs/protocol.md)."""
        if _WORLD not in self._queried:  # worldsim's answer is still to come
            return
        if not self.state.restart:  # a fresh run: what an agent holds from before is no claim
            self._claims.clear()
            return
        for r, claimed in sorted(self._claims.items()):
            ok = [x for x in claimed if self._entered is None or x in self._entered]
            for _ in range(len(claimed) - len(ok)):
                self.drops.drop("visited_unconfirmed")
            self._emit(self.state.merge_visited(ok, now))
        self._claims.clear()

    # ---- outputs ------------------------------------------------------------

    def _emit(self, outputs) -> None:
        for o in outputs:
            if isinstance(o, NewStage):
                si = o.input
                self.log.append_stage(si, o.reason, o.tick)  # durable before it is sent
                msg = encode(Stage(sender=SENDER, epoch=si.epoch, stage=si.stage,
                                   reason=o.reason, input=si.encode(), tick=o.tick))
                self.run_info.last_stage_msg = msg
                self._stage_pub.put(msg, attachment=self.keys.tag(
                    keys.stage(self.team), msg, self._stage_readers))
                if o.reason == "start" and self.state.missing_at_start:
                    gone = ",".join(f"agent-{r}" for r in self.state.missing_at_start)
                    self.out(f"START without {gone}: not here {self.cfg.start_wait:g} s after "
                             f"the coordinator started (no agent, or no pose); each joins "
                             f"when it comes")
                self.out(f"STAGE {si.epoch}.{si.stage} reason={o.reason} "
                         f"members={','.join(str(m.robot) for m in si.members)} "
                         f"visited={len(si.visited)}/{len(si.goal)} tick={o.tick} "
                         f"digest={o.digest[:12]}")
            elif isinstance(o, Report):
                d = o.detail
                self.out(f"DISAGREE {d['kind']} stage={d['epoch']}.{d['stage']} "
                         f"robots={','.join(map(str, d['robots']))}")
            elif isinstance(o, RunEnd):
                pass  # handled by the loop (_finish), after the outputs before it

    def _finish(self, ended: RunEnd) -> None:
        e = ended.end
        self.log.append_end(e.epoch, e.stage, e.status, e.visited, e.unreachable)
        msg = encode(e)
        self.run_info.last_end_msg = msg
        self._end_pub.put(msg, attachment=self.keys.tag(keys.end(self.team), msg,
                                                        self._end_readers))
        self._write_summary(e.status)
        extra = f" unreachable={','.join(e.unreachable)}" if e.unreachable else ""
        self.out(f"END status={e.status} stages={self.state.stages_sent} "
                 f"visited={len(e.visited)}/{len(self.state.goal)}{extra}")
        self.stop.wait(_END_LINGER)

    def snapshot(self) -> dict:
        d = self.state.snapshot()
        drops = Counter(d["drops"])
        drops.update(self.drops.snapshot())
        d["drops"] = dict(drops)
        d["log"] = str(self.cfg.log)
        d["restart"] = self.restart
        d["agent_replies"] = {str(k): v for k, v in self.run_info.agent_replies.items()}
        d["stage_msg"] = self.run_info.last_stage_msg  # the newest Stage message, whole
        d["end_msg"] = self.run_info.last_end_msg
        return d

    def _answer(self, q) -> None:
        try:
            q.reply(keys.state(self.team), msgpack.packb(self.snapshot(), use_bin_type=True),
                    encoding="application/msgpack")
        except Exception as e:  # a query that went away must not stop the loop
            self.drops.drop("query_reply_failed")
            print(f"coordinator: state reply failed: {e}", file=sys.stderr, flush=True)
        finally:
            q.drop()

    def summary(self, status: str) -> dict:
        st = self.state
        sim = (st.t_last - st.t_first) if st.t_first is not None and st.t_last is not None else 0.0
        snap = self.snapshot()
        return {
            "team": self.team, "world": st.world.name, "status": status,
            "epoch": st.epoch, "last_stage": snap["stage"], "stages": st.stages_sent,
            "reasons": dict(st.reasons), "sim_time": sim,
            "wall_time": time.monotonic() - self.run_info.wall0,
            "robots": {r: {"distance": v.distance, "energy": v.energy, "plan_ms": v.plan_ms,
                           "alive": v.alive} for r, v in ((str(k), v) for k, v in st.robots.items())},
            "visited": list(st.visited_ordered), "goal": list(st.goal),
            "unreachable": snap["unreachable"], "disagreements": snap["disagreements"],
            "drops": snap["drops"], "ignored_ids": snap["ignored_ids"], "log": str(self.cfg.log),
        }

    def _write_summary(self, status: str) -> None:
        p = self.cfg.summary
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(json.dumps(self.summary(status), indent=2, sort_keys=True) + "\n",
                           encoding="utf-8")
            os.replace(tmp, p)
        except OSError as e:
            print(f"coordinator: cannot write summary {p}: {e}", file=sys.stderr, flush=True)


def _agent_of(smp) -> str | None:
    """The role that may send on a sample's agent key (agent/<id>/...), if any."""
    r = keys.parse_robot(str(smp.key_expr))
    return None if r is None else agent_role(r)


def _this_run(records: list[dict]) -> list[dict]:
    """The stage records after the log's last `end`: the stages of the run going on."""
    out: list[dict] = []
    for r in records:
        if r.get("type") == "end":
            out = []
        elif r.get("type") == "stage":
            out.append(r)
    return out


def _count(x) -> bool:
    """An epoch or stage count we can go on from (+1 must still fit a message's int)."""
    return isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**62 - 1


def _drain(ch, limit: int = 4096):
    """Everything waiting in a channel now (at most `limit`), without blocking."""
    import zenoh

    for _ in range(limit):
        try:
            x = ch.try_recv()
        except zenoh.ZError:
            return
        if x is None:
            return
        yield x


def run(cfg: CoordinatorConfig, stop: threading.Event,
        out: Callable[[str], None] | None = None) -> int:
    """Run the coordinator until the End or the stop event; 0 on both."""
    return Coordinator(cfg, stop, out).run()
