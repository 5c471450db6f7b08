"""A robot that waits stage after stage takes every stage's parking spot: it drives to a
new one when the stage finds it in the way, and stops where it stands when the stage finds
it clear (as every replica's `park_spots` assumes).

Before, a Wait that followed a Wait "carried on": the robot parked once, at its first
Wait, and never again. Robots that had come through a door one by one stood where their
first parking left them while others arrived around them; in a 30-robot crowd in a chain
of rooms they boxed in the next one to leave, whose FindDoor timed out until the edge was
given up and the run ended `unreachable` with a room behind an open door.
"""

from __future__ import annotations

import dataclasses
import json

from agent.node import Agent, AgentConfig
from agent.parking import park_spots
from shared.core.actions import WAIT
from shared.core.stage import Member, StageInput
from shared.core.worldfile import parse_world
from shared.wire.messages import Scan, Stage, encode
from shared.wire.transport import ZenohArgs
from tests.integration.inprocess import _Session
from tests.unit.test_contention import CORRIDOR


def _stage(world, k: int, members) -> StageInput:
    first = StageInput.initial(world)
    # the whole goal visited: every replica's plan is Wait for all, so only parking moves
    return dataclasses.replace(first, stage=first.stage + k, members=tuple(members),
                               visited=tuple(world.goal))


def _scan(agent: Agent, tick: int, x: float, y: float) -> Scan:
    ranges = agent.controller.expected_ranges((x, y, 0.0))
    return Scan("worldsim", agent.robot, tick * 0.05, tick, ranges, x, y, 0.0, "c2")


def _robot_1(world) -> Agent:
    return Agent(AgentConfig(1, ZenohArgs(team=StageInput.initial(world).team), verbose=False),
                 world, _Session())


def _act(agent: Agent, si: StageInput, tick: int, y: float) -> None:
    """The stage formed at `tick`, then the scan after it (robot 1 at (7, y)): acted on."""
    assert agent.handle_stage(encode(Stage(sender="coordinator", epoch=si.epoch, stage=si.stage,
                                           reason="done", input=si.encode(), tick=tick)))
    agent.handle_scan(_scan(agent, tick + 1, 7.0, y))


def test_a_waiting_robot_parks_again_when_a_later_stage_finds_it_in_the_way():
    world = parse_world(json.dumps(CORRIDOR), "corridor")
    agent = _robot_1(world)
    clear = _stage(world, 0, [Member.at(1, "c2", (7.0, 1.0)), Member.at(2, "c2", (5.0, 1.0))])
    # robot 2 has come up beside robot 1, which now stands in its way
    crowded = _stage(world, 1, [Member.at(1, "c2", (7.0, 1.0)), Member.at(2, "c2", (7.0, 1.6))])
    spot = park_spots(agent.model, crowded, (WAIT, WAIT))[1]
    assert park_spots(agent.model, clear, (WAIT, WAIT))[1] is None and spot is not None
    for si, tick in ((clear, 5), (crowded, 10)):
        _act(agent, si, tick, 1.0)
        assert agent.held.sid == (si.epoch, si.stage) and agent.held.action.is_wait
    assert agent.controller._park == (spot[0], spot[1])  # driving to it, not standing still


def test_a_waiting_robot_the_next_stage_finds_clear_stops_where_it_stands():
    world = parse_world(json.dumps(CORRIDOR), "corridor")
    agent = _robot_1(world)
    crowded = _stage(world, 0, [Member.at(1, "c2", (7.0, 1.0)), Member.at(2, "c2", (7.0, 1.6))])
    # part of the way to its spot it stands clear: every replica takes it to stay there
    on_the_way = _stage(world, 1, [Member.at(1, "c2", (7.0, 0.85)),
                                   Member.at(2, "c2", (7.0, 1.6))])
    assert park_spots(agent.model, crowded, (WAIT, WAIT))[1] is not None
    assert park_spots(agent.model, on_the_way, (WAIT, WAIT))[1] is None
    for si, tick, y in ((crowded, 5, 1.0), (on_the_way, 10, 0.85)):
        _act(agent, si, tick, y)
    assert agent.controller._park is None
    cmd = agent.controller.step(0.6, (7.0, 0.85, 0.0), _scan(agent, 12, 7.0, 0.85).ranges,
                                agent.model.index["c2"])
    assert (cmd.vel, cmd.omega) == (0.0, 0.0)
