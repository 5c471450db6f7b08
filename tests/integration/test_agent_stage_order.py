"""Stages of consecutive ticks reach an agent before the scan between them.

Stage S+1 formed at tick T and S+2 at tick T+1 (two robots finishing one tick apart):
the agent acts on S+1 at scan T+1 and on S+2 at scan T+2, whether S+2 arrived before or
after it handled scan T+1 (in a loaded lockstep run either happens), so the run does not
depend on arrival order.
"""

from __future__ import annotations

import dataclasses

from agent.node import Agent, AgentConfig, _newest_stage
from coordinator.state import CoordinatorState, NewStage
from shared.core.worldfile import load_world
from shared.wire.messages import Stage, encode
from shared.wire.transport import ZenohArgs
from tests.integration.inprocess import _Session
from worldsim.engine import Engine, EngineConfig


def _setup():
    world = load_world("paper-office")
    eng = Engine(world, EngineConfig())
    coord = CoordinatorState(world, "t", robots=3)
    for r in (1, 2, 3):
        coord.on_join(str(r), 0.0)
        coord.on_pose(eng.pose_msg(r), 0.0, key_robot=r)
    first = next(o for o in coord.on_worldsim(True, 0.0) if isinstance(o, NewStage)).input
    agent = Agent(AgentConfig(1, ZenohArgs(team="t"), verbose=False), world, _Session())

    def stage(k: int, tick: int) -> bytes:
        si = dataclasses.replace(first, stage=first.stage + k)
        return encode(Stage(sender="coordinator", epoch=si.epoch, stage=si.stage,
                            reason="done", input=si.encode(), tick=tick))
    return eng, agent, stage


def _held_at(agent, eng, tick: int):
    scan = dataclasses.replace(eng.scan_msg(1), tick=tick)
    agent.handle_scan(scan)
    return agent.held.sid


def test_a_stage_overtaken_before_its_scan_is_still_acted_on_at_that_scan():
    order = {}
    for late in (False, True):  # the later stage comes after / before scan T+1
        eng, agent, stage = _setup()
        assert agent.handle_stage(stage(0, 5))
        seen = [_held_at(agent, eng, 6)]
        assert agent.handle_stage(stage(1, 10))
        if late:
            assert agent.handle_stage(stage(2, 11))
        seen.append(_held_at(agent, eng, 11))
        if not late:
            assert agent.handle_stage(stage(2, 11))
        seen.append(_held_at(agent, eng, 12))
        order[late] = seen
    assert order[False] == order[True]
    assert [s for _, s in order[True]] == [order[True][0][1], order[True][0][1] + 1,
                                          order[True][0][1] + 2]


def test_a_burst_plans_the_stage_before_the_newest_too():
    eng, agent, stage = _setup()
    _newest_stage(agent, [stage(0, 5), stage(1, 10), stage(2, 11)])
    assert agent.due is not None and agent.due[0] == 10 and agent.pending[0] == 11
    assert agent.drops.snapshot().get("stage-superseded") == 1
    first = agent.pending[1].sid[1] - 2
    assert _held_at(agent, eng, 11)[1] == first + 1
    assert _held_at(agent, eng, 12)[1] == first + 2
