"""The real coordinator process against fake agents and a fake worldsim on loopback Zenoh."""

from __future__ import annotations

import json
import signal
import time

import msgpack
import pytest

from shared.wire import keys
from shared.wire.messages import End, Event, Pose, Stage, decode, encode
from shared.core.quant import qpos
from shared.core.stage import StageInput
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.core.worldfile import load_world

pytestmark = pytest.mark.timeout(60)

TEAM = "itc"


def _recv(ch, timeout: float):
    """The next sample of a channel within `timeout` s, else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        x = ch.try_recv()
        if x is not None:
            return x
        time.sleep(0.005)
    return None


def _next_stage(ch, timeout: float = 5.0) -> tuple[Stage, StageInput]:
    smp = _recv(ch, timeout)
    assert smp is not None, "no stage within the deadline"
    msg = decode(smp.payload.to_bytes(), Stage)
    return msg, StageInput.decode(msg.input)


def _state(s) -> dict:
    replies = list(s.get(keys.state(TEAM), timeout=2.0))
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, replies
    return msgpack.unpackb(oks[0].payload.to_bytes(), raw=False)


def _wait_state(s, pred, timeout: float = 5.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        st = _state(s)
        if pred(st) or time.monotonic() > deadline:
            return st
        time.sleep(0.05)


def _poses(s, world, tick: int, robots=(1, 2, 3)):
    for r in world.robots:
        if r.id in robots:
            s.put(keys.pose(TEAM, r.id), encode(Pose(
                sender="worldsim", robot=r.id, t=tick * 0.05, tick=tick, x=r.position.x,
                y=r.position.y, theta=0.0, vertex=r.sector)))


def test_coordinator_process_stages_over_zenoh(tmp_path):
    from zenoh.handlers import FifoChannel

    world = load_world("paper-office")
    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    log = tmp_path / "stages.log"
    summary = tmp_path / "summary.json"
    cmd = python_cmd("coordinator", "--world", "paper-office", "--robots", "2", "--log", str(log),
                     "--summary", str(summary), "--team", TEAM, "--listen", ep)
    with Supervisor(log_dir=tmp_path / "logs") as sup:
        child = sup.start("coordinator", cmd)
        child.wait_ready(20.0)
        with open_session(ZenohArgs(team=TEAM, connect=(ep,))) as s:
            stages = s.declare_subscriber(keys.stage(TEAM), FifoChannel(64))
            ends = s.declare_subscriber(keys.end(TEAM), FifoChannel(8))
            ws = s.liveliness().declare_token(keys.alive(TEAM, "worldsim"))
            a1 = s.liveliness().declare_token(keys.alive(TEAM, "agent", 1))
            a2 = s.liveliness().declare_token(keys.alive(TEAM, "agent", 2))
            stranger = s.liveliness().declare_token(keys.alive(TEAM, "agent", 42))
            # the coordinator needs the poses after it has seen the tokens: repeat them
            # like worldsim's 20 Hz stream does until stage 1 is out
            msg = None
            deadline = time.monotonic() + 10.0
            tick = 0
            while msg is None and time.monotonic() < deadline:
                tick += 1
                _poses(s, world, tick, robots=(1, 2))
                smp = _recv(stages, 0.05)
                if smp is not None:
                    msg = decode(smp.payload.to_bytes(), Stage)
            assert msg is not None, child.lines[-10:]
            si = StageInput.decode(msg.input)
            assert (msg.reason, msg.epoch, msg.stage) == ("start", 1, 1)
            assert [m.robot for m in si.members] == [1, 2]
            assert si.visited == ("s4", "s9") and len(si.goal) == 12
            child.wait_line(lambda ln: ln.startswith("STAGE 1.1 reason=start members=1,2"), 5.0)

            # robot 1 finishes first: stage 2, with robot 1 where worldsim's pose has it
            # (the position its event claims, 9.0, is not evidence)
            done = Event(sender="1", robot=1, epoch=1, stage=1, event="done", vertex="s4",
                         x_um=qpos(9.0), y_um=qpos(8.0))
            s.put(keys.event(TEAM, 1), encode(done))
            msg2, si2 = _next_stage(stages)
            assert (msg2.reason, msg2.stage) == ("done", 2)
            assert si2.members[0].x_um == qpos(world.robots[0].position.x) != qpos(9.0)

            # the same event again, and a late one from robot 2: ignored, counted
            s.put(keys.event(TEAM, 1), encode(done))
            s.put(keys.event(TEAM, 2), encode(Event(sender="2", robot=2, epoch=1, stage=1,
                                                    event="done", vertex="s9", x_um=0, y_um=0)))
            s.put(keys.event(TEAM, 2), b"not msgpack")
            st = _wait_state(s, lambda d: d["drops"].get("event_stale", 0) >= 1
                             and d["drops"].get("event_decode", 0) >= 1)
            assert _recv(stages, 0.3) is None
            assert (st["epoch"], st["stage"], st["reason"]) == (1, 2, "done")
            assert st["drops"]["event_duplicate"] == 1 and st["drops"]["event_stale"] == 1
            assert st["drops"]["event_decode"] == 1
            assert st["ignored_ids"] == {"42": 1}
            assert st["members"] == [1, 2] and st["worldsim_alive"] is True
            assert st["robots"]["1"]["alive"] and st["robots"]["1"]["vertex"] == "s4"
            assert st["visited"] == ["s4", "s9"] and st["stage_digest"] == si2.digest()
            assert st["beliefs"]["d3-4"] == pytest.approx(
                world.doors[[d.id for d in world.doors].index("d3-4")].open_probability)
            assert decode(st["stage_msg"], Stage).stage == 2

            # agent 2 dies: a stage without it
            a2.undeclare()
            msg3, si3 = _next_stage(stages)
            assert (msg3.reason, msg3.stage) == ("leave", 3)
            assert [m.robot for m in si3.members] == [1]
            assert _recv(ends, 0.05) is None

            child.signal(signal.SIGTERM)
            t0 = time.monotonic()
            rc = child.proc.wait(timeout=5)
            took = time.monotonic() - t0
            for tok in (ws, a1, stranger):
                tok.undeclare()
        assert rc == 0 and took < 2.0, (rc, took, child.lines[-5:])
    assert any(ln.startswith("STOP ") for ln in child.lines)
    summ = json.loads(summary.read_text())
    assert summ["status"] == "stopped" and summ["stages"] == 3
    assert summ["reasons"] == {"start": 1, "done": 1, "leave": 1}
    from shared.wire.stagelog import replay

    rp = replay(log)
    assert [(r["epoch"], r["stage"], r["reason"]) for r in rp.records] == [
        (1, 1, "start"), (1, 2, "done"), (1, 3, "leave")]


def test_coordinator_restarts_from_its_log_merges_agents_visited_and_ends(tmp_path):
    from zenoh.handlers import FifoChannel

    world = load_world("paper-office")
    goal = list(world.goal)
    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    log = tmp_path / "stages.log"
    summary = tmp_path / "summary.json"
    cmd = python_cmd("coordinator", "--world", "paper-office", "--robots", "2", "--log", str(log),
                     "--summary", str(summary), "--team", TEAM, "--listen", ep,
                     "--settle", "0.2", "--query-timeout", "1.0")
    with Supervisor(log_dir=tmp_path / "logs") as sup:
        first = sup.start("coordinator", cmd)
        first.wait_ready(20.0)
        with open_session(ZenohArgs(team=TEAM, connect=(ep,))) as s:
            stages = s.declare_subscriber(keys.stage(TEAM), FifoChannel(64))
            ends = s.declare_subscriber(keys.end(TEAM), FifoChannel(8))
            # robot 1's agent has seen every goal sector but s12 (worldsim poses the
            # coordinator missed while it was down); robot 2's agent knows less. Before
            # stage 1.1 exists they hold nothing, as real agents (the coordinator asks
            # joining agents on a fresh start too)
            answers = {1: goal[:-1], 2: ["s9"]}
            held = [None]
            qs = [s.declare_queryable(keys.agent_state(TEAM, r),
                                      lambda q, r=r: q.reply(keys.agent_state(TEAM, r), msgpack.packb(
                                          {"visited": answers[r], "epoch": 1, "stage": 1}
                                          if held[0] else {"visited": [], "epoch": 0, "stage": 0})))
                  for r in (1, 2)]
            toks = [s.liveliness().declare_token(keys.alive(TEAM, "worldsim"))] + [
                s.liveliness().declare_token(keys.alive(TEAM, "agent", r)) for r in (1, 2)]
            tick, msg = 0, None
            while msg is None and tick < 200:
                tick += 1
                _poses(s, world, tick, robots=(1, 2))
                smp = _recv(stages, 0.05)
                msg = smp and decode(smp.payload.to_bytes(), Stage)
            assert msg is not None and (msg.epoch, msg.stage) == (1, 1)
            held[0] = msg
            first.signal(signal.SIGKILL)  # a crash: no summary, no end
            assert first.proc.wait(timeout=5) == -signal.SIGKILL

            second = sup.start("coordinator2", cmd)
            ready = second.wait_ready(20.0)
            assert "epoch=2" in ready and "next_stage=2" in ready and "restart=1" in ready
            msg2 = None
            while msg2 is None and tick < 400:
                tick += 1
                _poses(s, world, tick, robots=(1, 2))
                smp = _recv(stages, 0.05)
                msg2 = smp and decode(smp.payload.to_bytes(), Stage)
            assert msg2 is not None, second.lines[-10:]
            si = StageInput.decode(msg2.input)
            assert (msg2.reason, msg2.epoch, msg2.stage) == ("restart", 2, 2)
            assert list(si.visited) == goal[:-1] and [m.robot for m in si.members] == [1, 2]

            # robot 2 reaches the last unexplored sector: the end
            s.put(keys.pose(TEAM, 2), encode(Pose(sender="worldsim", robot=2, t=99.0, tick=tick + 1,
                                                  x=1.0, y=1.0, theta=0.0, vertex=goal[-1])))
            smp = _recv(ends, 5.0)
            assert smp is not None, second.lines[-10:]
            end = decode(smp.payload.to_bytes(), End)
            assert (end.status, end.epoch, end.stage, list(end.visited)) == ("complete", 2, 2, goal)
            assert second.proc.wait(timeout=5) == 0
            for x in toks + qs:
                x.undeclare()
    # the run's stages: the first coordinator's (1.1, from its log) and the second's (2.2)
    assert any(ln.startswith("END status=complete stages=2 visited=12/12") for ln in second.lines)
    summ = json.loads(summary.read_text())
    assert summ["status"] == "complete" and summ["epoch"] == 2 and summ["sim_time"] > 0
    assert summ["stages"] == 2 and summ["reasons"] == {"start": 1, "restart": 1}
    from shared.wire.stagelog import replay

    rp = replay(log)
    assert [r["type"] for r in rp.records] == ["stage", "stage", "end"] and rp.ended
