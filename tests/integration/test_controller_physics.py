"""The controller in closed loop with the pymunk world: operators, straight drives,
closed doors, and the paper's team run (Table 1) with the real worldsim engine, coordinator
state machine and agents in one process, without Zenoh (tests/integration/inprocess.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from agent.controller import Controller
from shared.core.actions import FD, GT, TD, Action
from shared.core.model import Model
from shared.core.worldfile import load_world
from worldsim.physics import PhysicsWorld
from tests.integration.inprocess import run_team
from tests.table1 import COLUMNS

pytestmark = pytest.mark.timeout(60)

CONTROL_DT = 0.05  # 20 Hz
WORLD = load_world("paper-office")
MODEL = Model(WORLD)
I = MODEL.index


@dataclass
class Leg:
    """One operator as driven: where it started and ended, its plan, its trace."""

    label: str
    start: tuple[float, float]
    end_point: tuple[float, float]
    planned: tuple[tuple[float, float], ...]
    trace: list[tuple[float, float]]
    state: str
    reason: str
    door: str
    duration: float


def drive(start, theta, ops, doors=None, t_op=40.0, parked=()):
    """Drive one robot through `ops` (built from the vertex it is in); stop between them.
    `parked` robots stand still where they are put (obstacles the map does not know)."""
    ph = PhysicsWorld(WORLD, seed=0, doors=doors)
    ph.add_robot(1, start[0], start[1], theta)
    for k, (px, py) in enumerate(parked):
        ph.add_robot(10 + k, px, py, 0.0)
    ctl = Controller(MODEL)
    substeps = round(CONTROL_DT / ph.dt)
    v = MODEL.localise(start)
    vertices = [MODEL.ids[v]]
    legs: list[Leg] = []
    t = 0.0
    for make in ops:
        a = make(v)
        pose = ph.pose(1)
        ctl.set_operator(v, a, pose, t)
        leg = Leg(MODEL.label(v, a), pose[:2], tuple(MODEL.end_point(v, a, pose[:2])),
                  ctl.path, [], "running", "", "", 0.0)
        t0 = t
        while t - t0 < t_op:
            pose = ph.pose(1)
            nv = MODEL.localise(pose[:2], v)
            if nv != v:
                vertices.append(MODEL.ids[nv])
                v = nv
            leg.trace.append(pose[:2])
            cmd = ctl.step(t, pose, ph.ranges(1), v)
            if cmd.state != "running":
                leg.state, leg.reason, leg.door = cmd.state, cmd.reason, cmd.door
                break
            ph.command(1, cmd.vel, cmd.omega)
            for _ in range(substeps):
                ph.step()
            t += CONTROL_DT
        leg.duration = t - t0
        legs.append(leg)
        if leg.state != "done":
            break
        ph.command(1, 0.0, 0.0)
        for _ in range(40):  # brake to a stop before the next operator
            ph.step()
        t += 40 * ph.dt
        nv = MODEL.localise(ph.pose(1)[:2], v)
        if nv != v:
            vertices.append(MODEL.ids[nv])
            v = nv
    return legs, vertices


def fd(door):
    return lambda v: Action(FD, I[door])


def td(sector):
    return lambda v: Action(TD, I[sector])


def gt(sector):
    return lambda v: Action(GT, I[sector])


def _seg_dist(p, a, b) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / L2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def _max_deviation(leg: Leg) -> float:
    """Largest distance of the driven trace from the straight start -> end point line
    (extended to the goal point the operator drives on to)."""
    goal = leg.planned[-1]
    return max(min(_seg_dist(p, leg.start, leg.end_point), _seg_dist(p, leg.end_point, goal))
               for p in leg.trace)


def _check(legs, vertices, expected_vertices, labels, time_bound):
    assert [lg.label for lg in legs] == labels
    assert all(lg.state == "done" for lg in legs), [(lg.label, lg.state, lg.reason) for lg in legs]
    assert vertices == expected_vertices
    assert sum(lg.duration for lg in legs) < time_bound
    free = [lg for lg in legs if len(lg.planned) == 2]  # the straight line was clear
    assert free
    for lg in free:
        assert _max_deviation(lg) < 0.3, (lg.label, _max_deviation(lg))


def test_robot1_crosses_s3_into_the_hall():
    legs, vertices = drive((9.25, 8.25), 0.0, [fd("d3-4"), td("s3"), fd("d2-3"), td("s2")])
    _check(legs, vertices, ["s4", "d3-4", "s3", "d2-3", "s2"],
           COLUMNS[1][:4], 40.0)
    # the free drives are the planner's straight lines, within a few centimetres
    assert _max_deviation(legs[0]) < 0.05 and _max_deviation(legs[1]) < 0.05


def test_robot3_goes_round_the_corridor():
    legs, vertices = drive((4.0, 8.25), 0.0, [fd("d1-2a"), td("s1"), fd("d1-8"), td("s8"),
                                              gt("s7"), gt("s6"), gt("s5")])
    _check(legs, vertices, ["s2", "d1-2a", "s1", "d1-8", "s8", "s7", "s6", "s5"],
           COLUMNS[3], 80.0)
    # GoTo(S7, S6) leaves the S1/S7 wall corner and the D1,7 disc aside; GoTo(S6, S5)
    # passes under D3,6 without entering its disc (the vertex sequence proves it)
    assert len(legs[5].planned) == 3 and len(legs[6].planned) == 3
    for p in legs[6].trace:
        assert math.hypot(p[0] - 9.5, p[1] - 2.0) > 0.5


def test_robot2_walks_the_enfilade():
    legs, vertices = drive((12.75, 9.0), 0.0, [fd("d9-10"), td("s10"), fd("d10-11"), td("s11"),
                                               fd("d11-12"), td("s12")])
    _check(legs, vertices, ["s9", "d9-10", "s10", "d10-11", "s11", "d11-12", "s12"],
           COLUMNS[2][:6], 50.0)


def test_traverse_into_closed_door_fails_naming_it():
    ph_doors = PhysicsWorld(WORLD, seed=0).doors
    assert ph_doors["d3-6"] is False  # closed by default (seed 0)
    # inside the D3,6 disc on the S3 side, facing away: turns, sees the door, fails
    legs, vertices = drive((9.5, 2.4), math.pi / 2, [td("s6")])
    assert vertices == ["d3-6"]
    (leg,) = legs
    assert (leg.state, leg.reason, leg.door) == ("failed", "door closed", "d3-6")
    assert leg.duration < 3.0


def test_find_closed_door_fails_before_reaching_it():
    legs, vertices = drive((9.5, 4.3), 0.0, [fd("d3-6")])
    (leg,) = legs
    assert (leg.state, leg.reason, leg.door) == ("failed", "door closed", "d3-6")
    assert vertices == ["s3"] and leg.duration < 5.0


def test_open_door_is_passed():
    legs, vertices = drive((9.5, 2.4), math.pi / 2, [td("s6")], doors={"d3-6": True})
    assert legs[0].state == "done" and vertices == ["d3-6", "s6"]


@pytest.mark.parametrize("start,theta,op,parked,target", [
    ((5.5, 1.0), 0.0, gt("s5"), [(7.5, 1.1)], "s5"),  # a robot parked on the corridor line
    ((5.5, 1.0), 0.0, gt("s5"), [(7.5, 0.5), (7.5, 1.1)], "s5"),  # two: one narrow way round
    ((9.25, 8.25), 0.0, fd("d3-4"), [(9.2, 7.6)], "d3-4"),  # one in front of the door
    ((12.75, 9.0), 0.0, fd("d9-10"), [(12.0, 8.55)], "d9-10"),  # local minimum: wall follow
])
def test_unknown_obstacles_are_driven_round(start, theta, op, parked, target):
    legs, vertices = drive(start, theta, [op], parked=parked)
    assert legs[0].state == "done", (legs[0].state, legs[0].reason)
    assert vertices[-1] == target and len(vertices) == 2
    assert legs[0].duration < 20.0


TABLE1 = COLUMNS


def _team(theta=0.0, seed=0, noise=0.0):
    """The paper team in process: worldsim's engine, the coordinator's state machine and
    the three agents, without Zenoh (tests/integration/inprocess.py); 120 s at most."""
    return run_team(WORLD, seed=seed, noise=noise, theta=theta, max_ticks=2400)


def test_team_run_reproduces_table1_columns():
    run = _team()
    assert run.status == "complete"
    assert run.visited == tuple(s.id for s in WORLD.sectors)
    assert run.sequences() == TABLE1
    assert run.failures == []
    assert run.vertices == {
        1: ["s4", "d3-4", "s3", "d2-3", "s2"],
        2: ["s9", "d9-10", "s10", "d10-11", "s11", "d11-12", "s12"],
        3: ["s2", "d1-2a", "s1", "d1-8", "s8", "s7", "s6", "s5"],
    }
    assert all(st.reason in ("start", "done") for st in run.stages)
    assert run.disagreements == []  # every replica's digests agreed at every stage
    assert run.time < 60.0


def test_team_run_is_deterministic():
    a, b = _team(), _team()
    assert a.stages == b.stages and a.trace == b.trace


@pytest.mark.parametrize("theta,seed,noise", [(math.pi, 1, 0.0), (math.pi / 2, 2, 0.02),
                                              (-math.pi / 2, 3, 0.02)])
def test_table1_holds_for_other_headings_furniture_and_range_noise(theta, seed, noise):
    run = _team(theta, seed, noise)
    assert run.status == "complete" and run.sequences() == TABLE1 and run.failures == []
    assert run.disagreements == []
