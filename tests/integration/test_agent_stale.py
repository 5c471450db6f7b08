"""An agent whose stage went stale (it was frozen past the lease) stands still on every
scan until a newer stage comes, even when the stale stage was still pending: planned
just before the freeze, due at the first scan after it (found by the hung-agent fault
test, which SIGSTOPs an agent right after it printed its ACT)."""

from __future__ import annotations

from agent.node import Agent, AgentConfig
from coordinator.state import CoordinatorState, NewStage
from shared.core.worldfile import load_world
from shared.wire import keys
from shared.wire.messages import Cmd, Stage, decode, encode
from shared.wire.transport import ZenohArgs
from tests.integration.inprocess import _Session
from worldsim.engine import Engine, EngineConfig

TEAM = "stale"


def _first_stage(world, eng: Engine) -> bytes:
    coord = CoordinatorState(world, TEAM, robots=len(eng.robot_ids))
    outs = []
    for r in eng.robot_ids:
        outs += coord.on_join(str(r), 0.0)
    outs += coord.on_worldsim(True, 0.0)
    for r in eng.robot_ids:
        outs += coord.on_pose(eng.pose_msg(r), eng.t, key_robot=r)
    out = [o for o in outs if isinstance(o, NewStage)]
    si = out[0].input
    return encode(Stage(sender="coordinator", epoch=si.epoch, stage=si.stage, reason=out[0].reason,
                        input=si.encode(), tick=out[0].tick))


def _cmds(session: _Session, rid: int) -> list[Cmd]:
    return [decode(p, Cmd) for k, p in session.outbox if k == keys.cmd(TEAM, rid)]


def test_a_pending_stage_that_went_stale_is_not_acted_on():
    world = load_world("paper-office")
    eng = Engine(world, EngineConfig(lockstep=True))
    rid = min(eng.robot_ids)
    session = _Session()
    agent = Agent(AgentConfig(rid, ZenohArgs(team=TEAM), verbose=False), world, session)
    assert agent.handle_stage(_first_stage(world, eng)) and agent.pending is not None
    agent.mark_stale("frozen (test)")  # SIGSTOP between the plan and its first scan
    for _ in range(40):  # well past the controller's progress timeout
        eng.advance()
        session.outbox.clear()
        assert agent.handle_scan(eng.scan_msg(rid))
        cmds = _cmds(session, rid)
        assert cmds and all(c.vel == 0.0 and c.omega == 0.0 for c in cmds), cmds
        assert not [k for k, _ in session.outbox if k == keys.event(TEAM, rid)]
    assert agent.stale is not None and agent.pending is None


def test_without_a_newer_stage_the_stale_one_is_acted_on_after_the_wait():
    world = load_world("paper-office")
    eng = Engine(world, EngineConfig(lockstep=True))
    rid = min(eng.robot_ids)
    session = _Session()
    cfg = AgentConfig(rid, ZenohArgs(team=TEAM), verbose=False, stale_wait=0.0)
    agent = Agent(cfg, world, session)
    agent.handle_stage(_first_stage(world, eng))
    agent.mark_stale("frozen (test)")
    eng.advance()
    agent.handle_scan(eng.scan_msg(rid))  # the pending stage is held, still
    agent.check_stale(agent.stale_since + 1.0)  # no newer stage came: act on it again
    moved = False
    for _ in range(10):
        eng.advance()
        session.outbox.clear()
        agent.handle_scan(eng.scan_msg(rid))
        moved |= any(c.vel or c.omega for c in _cmds(session, rid))
    assert agent.stale is None and moved
