"""Contention and failures beyond the paper: parking, doors shared one side at a time,
commitment, bodies, failures learned by their own evidence (docs/protocol.md)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from agent.parking import DOOR_CLEAR, PORTAL_CLEAR, ROBOT_CLEAR, park_spots
from coordinator.state import DETOUR_FREE, MAX_TRIES, NewStage
from shared.core.actions import FD, GT, TD, WAIT, Action
from shared.core.contention import blocking_doors, edge_failures, exit_point, share_doors
from shared.core.model import TRIES, Model
from shared.core.planners import Planner
from shared.core.quant import qpos
from shared.core.stage import Body, Member, StageInput
from shared.core.worldfile import load_world, parse_world
from shared.wire.messages import Event
from tests.unit.test_coordinator import START, TINY, pose, stages, started

pytestmark = pytest.mark.timeout(60)

# a corridor of two parts (c1 | c2, an open shared wall at x = 4) and a room r above c2
CORRIDOR = {
    "format": "nashteam-world", "version": 1, "name": "corridor",
    "workspace": {"width": 8.0, "height": 6.0},
    "parameters": {"a": 3.0, "R": 20.0, "door_radius": 0.5, "robot_diameter": 0.55},
    "sectors": [
        {"id": "c1", "kind": "corridor", "rect": [0, 0, 4, 2]},
        {"id": "c2", "kind": "corridor", "rect": [4, 0, 8, 2]},
        {"id": "r", "rect": [4, 2, 8, 6]},
    ],
    "links": [["c1", "c2"]],
    "doors": [{"id": "d", "centre": [6, 2], "open_probability": 0.9, "sectors": ["c2", "r"]}],
    "robots": [
        {"id": 1, "start": "c1", "position": [1.0, 1.0]},
        {"id": 2, "start": "c2", "position": [7.0, 1.0]},
        {"id": 3, "start": "c2", "position": [5.0, 0.6]},
    ],
    "goal": "all",
}


@pytest.fixture
def world():
    return parse_world(json.dumps(TINY), "tiny")


@pytest.fixture
def corridor():
    return parse_world(json.dumps(CORRIDOR), "corridor")


def _stage(world, members, **kw) -> StageInput:
    first = StageInput.initial(world)
    return dataclasses.replace(first, members=tuple(members), **kw)


# ---- parking ----------------------------------------------------------------------

def test_a_robot_waiting_in_an_opening_parks_clear_of_it_and_of_the_others(corridor):
    m = Model(corridor)
    r = corridor.params.robot_diameter / 2
    # robot 1 has just crossed the portal x = 4 (GoTo done on its first tick in c2)
    st = _stage(corridor, [Member.at(1, "c2", (4.1, 1.0)), Member.at(2, "c2", (7.0, 1.0)),
                           Member.at(3, "c2", (5.0, 0.6))])
    spots = park_spots(m, st, (WAIT, WAIT, WAIT))
    p = spots[1]
    assert p is not None and p[0] - 4.0 >= r + PORTAL_CLEAR - 1e-9
    assert math.hypot(p[0] - 6.0, p[1] - 2.0) >= 0.5 + r + DOOR_CLEAR - 1e-9
    for other in (2, 3):
        q = spots[other] or st.members[other - 1].position
        assert math.hypot(p[0] - q[0], p[1] - q[1]) >= 2 * r + ROBOT_CLEAR - 1e-9
    # it parks at a side wall, out of the corridor's lane
    assert min(p[1], 2.0 - p[1]) < 0.5


def test_a_robot_standing_clear_stays_and_two_parkers_never_share_a_spot(corridor):
    m = Model(corridor)
    st = _stage(corridor, [Member.at(1, "c2", (4.05, 0.9)), Member.at(2, "c2", (4.05, 1.2)),
                           Member.at(3, "c2", (7.2, 0.5))])
    spots = park_spots(m, st, (WAIT, WAIT, WAIT))
    assert spots[3] is None  # clear of the portal and the door already
    a, b = spots[1], spots[2]
    assert a is not None and b is not None and math.hypot(a[0] - b[0], a[1] - b[1]) > 0.5
    assert park_spots(m, st, (WAIT, WAIT, WAIT)) == spots  # deterministic


def test_a_moving_robot_gets_no_spot_and_a_robot_in_a_door_stays(corridor):
    m = Model(corridor)
    st = _stage(corridor, [Member.at(1, "c1", (3.9, 1.0)), Member.at(2, "d", (6.0, 2.0)),
                           Member.at(3, "c2", (5.0, 0.6))])
    acts = (Action(GT, m.index["c2"]), WAIT, WAIT)
    spots = park_spots(m, st, acts)
    assert 1 not in spots and spots[2] is None


def test_a_robot_waiting_in_a_door_believed_closed_backs_out_to_the_side_it_came_from(corridor):
    """A door found closed has no way out in the model (its belief is 0): a robot left
    waiting in it stood in the opening for the rest of the run, in a 1 m corridor in
    everyone's way. It backs out to its side's exit point, clear of the others; with the
    door believed open it stays, as before (it leaves by a planned action)."""
    m = Model(corridor)
    closed = tuple((d, 0 if d == "d" else p) for d, p in StageInput.initial(corridor).beliefs)
    for y, side in ((1.7, "c2"), (2.3, "r")):
        st = _stage(corridor, [Member.at(1, "c1", (1.0, 1.0)), Member.at(2, "d", (6.1, y)),
                               Member.at(3, "c2", (5.0, 0.6))], beliefs=closed)
        spot = park_spots(m, st, (WAIT, WAIT, WAIT))[2]
        assert spot is not None and m.localise(spot, m.index["d"]) == m.index[side]
        assert spot == exit_point(m, m.index["d"], m.index[side], [(1.0, 1.0), (5.0, 0.6)])
        assert park_spots(m, dataclasses.replace(st, beliefs=StageInput.initial(corridor).beliefs),
                          (WAIT, WAIT, WAIT))[2] is None
    # a robot a little off that exit: the backing robot slides past it; one on it: it waits
    ex = exit_point(m, m.index["d"], m.index["c2"], ())
    for dx, stays in ((0.5, False), (0.0, True)):
        st = _stage(corridor, [Member.at(1, "c2", (ex[0] + dx, ex[1])),
                               Member.at(2, "d", (6.0, 1.8))], beliefs=closed)
        spot = park_spots(m, st, (WAIT, WAIT))[2]
        assert (spot is None) == stays
        assert stays or math.dist(spot, st.members[0].position) >= corridor.params.robot_diameter


# ---- one side at a time through a door ----------------------------------------------

def test_robots_meeting_in_a_door_pass_one_side_at_a_time(corridor):
    m = Model(corridor)
    d, c2, r = m.index["d"], m.index["c2"], m.index["r"]
    # robot 1 in the door going down into c2, robot 2 in c2 heading for the door
    st = _stage(corridor, [Member.at(1, "d", (6.0, 2.1)), Member.at(2, "c2", (6.2, 0.8)),
                           Member.at(3, "c2", (5.0, 0.6))])
    acts = (Action(TD, c2), Action(FD, d), WAIT)
    assert share_doors(m, st, [d, c2, c2], acts) == (Action(TD, c2), WAIT, WAIT)
    # the same direction too: a door holds one robot, the next one waits outside
    acts = (Action(TD, r), Action(FD, d), WAIT)
    assert share_doors(m, st, [d, c2, c2], acts) == (Action(TD, r), WAIT, WAIT)
    # one robot for a door is no contention
    acts = (Action(TD, r), Action(GT, m.index["c1"]), WAIT)
    assert share_doors(m, st, [d, c2, c2], acts) == acts


def test_two_robots_head_on_inside_one_door_the_second_backs_out_the_winners_way(corridor):
    m = Model(corridor)
    d, c2, r = m.index["d"], m.index["c2"], m.index["r"]
    st = _stage(corridor, [Member.at(1, "d", (6.0, 1.8)), Member.at(2, "d", (6.1, 2.3)),
                           Member.at(3, "c1", (1.0, 1.0))])
    # robot 1 (nearer the centre? no: 0.2 vs 0.32 m) goes up into r, robot 2 down into c2
    out = share_doors(m, st, [d, d, m.index["c1"]], (Action(TD, r), Action(TD, c2), WAIT))
    assert out == (Action(TD, r), Action(TD, r), WAIT)


def test_from_both_sides_the_nearer_goes_first_and_a_robot_at_rest_in_a_door_is_sent_out(corridor):
    m = Model(corridor)
    d, c2, r = m.index["d"], m.index["c2"], m.index["r"]
    st = _stage(corridor, [Member.at(1, "r", (6.0, 3.5)), Member.at(2, "c2", (6.0, 1.0)),
                           Member.at(3, "c1", (1.0, 1.0))])
    acts = (Action(FD, d), Action(FD, d), WAIT)
    assert share_doors(m, st, [r, c2, m.index["c1"]], acts) == (WAIT, Action(FD, d), WAIT)
    st = _stage(corridor, [Member.at(1, "d", (6.0, 2.0)), Member.at(2, "c2", (6.0, 1.0)),
                           Member.at(3, "c1", (1.0, 1.0))])
    out = share_doors(m, st, [d, c2, m.index["c1"]], (WAIT, Action(FD, d), WAIT))
    assert out == (Action(TD, r), WAIT, WAIT)  # sent out; the comer waits for the door


def test_the_paper_office_never_shares_a_door_so_table1_is_the_game_unchanged():
    """Replicas of bodies plan every Table 1 stage exactly as the paper's points do."""
    from shared.core.logsim import simulate

    world = load_world("paper-office")
    points, bodies = Planner(world), Planner(world, bodies=True)
    for mode in ("sync", "event"):
        for rec in simulate(world, mode).stages:
            a, b = points.plan(rec.input), bodies.plan(rec.input)
            assert a.solution_digest == b.solution_digest and a.cost == b.cost


# ---- commitment -----------------------------------------------------------------

def test_a_robot_is_not_sent_straight_back_where_it_came_from_when_nothing_changed(corridor):
    """The corridor-portal hop: a robot standing on the portal it just crossed has a free
    GoTo back; with `came_from` the replicas do not give it."""
    planner = Planner(corridor)
    m = planner.model()
    on_portal = Member.at(1, "c2", (4.0, 1.0))
    st = _stage(corridor, [on_portal], visited=("c1",), goal=("c1", "c2", "r"))
    st = dataclasses.replace(st, members=(dataclasses.replace(on_portal, came_from="c1"),))
    game = planner.game(st)[1]
    assert all(o.action.target != m.index["c1"] for o in game.options[0])
    plan = planner.plan(st)
    assert plan.actions[0] != Action(GT, m.index["c1"])


def test_the_coordinator_marks_where_a_robot_came_from_only_when_nothing_else_changed(world):
    s = started(world, 2)
    first = s.current.input
    # robot 2 pushed into door d23 (no visit, no belief or membership change)
    s.on_pose(pose(1, tick=2), 0.0, 1)
    s.on_pose(pose(2, vertex="d23", x=7.9, y=2.0, tick=2), 0.0, 2)
    ev = Event(sender="2", robot=2, epoch=1, stage=first.stage, event="vertex", vertex="d23",
               x_um=qpos(7.9), y_um=qpos(2.0), tick=2)
    nxt = stages(s.on_event(ev, 0.0, 2))[0].input
    assert [m.came_from for m in nxt.members] == ["", "s2"]
    # robot 2 slips back into s2 while robot 1 sees d12 closed: the belief changes, so the
    # stage brings something new and nothing is banned
    # (robot 1 stands in front of d12: the poses' evidence for that door)
    s.on_pose(pose(1, x=3.2, y=2.0, tick=3), 0.0, 1)
    s.on_pose(pose(2, vertex="s2", x=7.3, y=2.0, tick=3), 0.0, 2)
    ev = Event(sender="1", robot=1, epoch=1, stage=nxt.stage, event="failed", vertex="s1",
               x_um=qpos(3.2), y_um=qpos(2.0), reason="door closed", door="d12", tick=3,
               target="d12")
    out = stages(s.on_event(ev, 0.0, 1))[0].input
    assert out.beliefs != nxt.beliefs and all(m.came_from == "" for m in out.members)


# ---- bodies -----------------------------------------------------------------------

def test_a_body_in_a_doorway_closes_the_door_until_it_is_seen_out(corridor):
    """The braked body in a doorway: robot 3's agent died inside door d."""
    planner = Planner(corridor, bodies=True)
    st = _stage(corridor, [Member.at(1, "c2", (5.0, 1.0))], visited=("c1", "c2"),
                bodies=(Body(3, qpos(6.0), qpos(2.1)),))
    assert blocking_doors(corridor, st) == ("d",)
    assert ("c2", "d", TRIES) in edge_failures(corridor, st)
    plan = planner.plan(st)
    assert plan.status == "unreachable" and plan.unreachable == ("r",)
    clear = dataclasses.replace(st, bodies=(Body(3, qpos(7.5), qpos(0.5)),))
    assert blocking_doors(corridor, clear) == ()
    assert planner.plan(clear).actions[0] == Action(FD, planner.model().index["d"])


def test_the_coordinator_carries_dead_robots_as_bodies_and_ends_unreachable_behind_one(world):
    s = started(world, 3)
    # robot 3 dies in a corner of s1: a body, out of everyone's way
    s.on_pose(pose(3, x=0.5, y=3.5, tick=2), 0.0, 3)
    st = stages(s.on_leave("3", 0.0))[0].input
    assert [b.robot for b in st.bodies] == [3] and [m.robot for m in st.members] == [1, 2]
    assert st.bodies[0].position == pytest.approx((0.5, 3.5))
    # robot 2 dies inside d23, the only way to s3: nothing left to explore with
    s.on_pose(pose(2, vertex="d23", x=8.0, y=2.0, tick=3), 0.0, 2)
    assert stages(s.on_leave("2", 0.0)) == []
    assert s.ended.end.status == "unreachable" and s.ended.end.unreachable == ("s3",)


# ---- failures learned from evidence ------------------------------------------------

def _timeout(s, robot, target, tick, x=1.0, y=1.0):
    cur = s.current.input
    for r in (m.robot for m in cur.members):
        if r != robot:
            s.on_pose(pose(r, tick=tick), 0.0, r)
    s.on_pose(pose(robot, tick=tick, x=x, y=y), 0.0, robot)
    ev = Event(sender=str(robot), robot=robot, epoch=cur.epoch, stage=cur.stage,
               event="failed", vertex=cur.members[robot - 1].vertex, x_um=qpos(x),
               y_um=qpos(y), reason="timeout", tick=tick, target=target)
    return [o for o in s.on_event(ev, 0.0, robot) if isinstance(o, NewStage)]


def test_a_repeated_timeout_weighs_then_excludes_its_edge_and_the_run_ends_unreachable(world):
    s = started(world, 1)
    counts = [_timeout(s, 1, "d12", tick=2 + k)[0].input.blocked for k in range(TRIES - 1)]
    assert counts == [(("s1", "d12", 1),), (("s1", "d12", 2),)]
    m = Planner(world).model_for(s.current.input)
    assert m.edges[(m.index["s1"], m.index["d12"])].factor == pytest.approx(
        3 * Model(world).edges[(m.index["s1"], m.index["d12"])].factor)
    # the third timeout leaves the only route out: no route left, the run ends and names them
    assert _timeout(s, 1, "d12", tick=10) == []
    assert s.ended.end.status == "unreachable" and s.ended.end.unreachable == ("s2", "s3")


def _moved(s, robot, kind, vertex, x, y, tick, target):
    """Robot `robot` seen at (x, y) in `vertex` at `tick`, and its event of that; the
    stage it forms (or [])."""
    cur = s.current.input
    for m in cur.members:
        if m.robot != robot:
            s.on_pose(pose(m.robot, tick=tick), 0.0, m.robot)
    s.on_pose(pose(robot, vertex=vertex, x=x, y=y, tick=tick), 0.0, robot)
    ev = Event(sender=str(robot), robot=robot, epoch=cur.epoch, stage=cur.stage, event=kind,
               vertex=vertex, x_um=qpos(x), y_um=qpos(y), tick=tick, target=target)
    return [o for o in s.on_event(ev, 0.0, robot) if isinstance(o, NewStage)]


def test_an_action_that_keeps_taking_its_robot_into_the_same_third_vertex_fails_its_edge(world):
    """Robot 2's FindDoor d23 from s2 takes it into d12 again and again (a disc that closes
    a narrow corridor, left backwards and entered again): from the third time on, each
    counts as a failure of (s2, d23), until the edge is out and the run ends."""
    s = started(world, 2)
    tick, blocked = 2, []
    for _ in range(DETOUR_FREE + TRIES):
        out = _moved(s, 2, "vertex", "d12", 4.1, 2.0, tick, "d23")  # into d12 instead
        blocked.append(dict(((a, b), c) for a, b, c in out[0].input.blocked).get(("s2", "d23"))
                       if out else "end")
        if out:
            _moved(s, 2, "done", "s2", 5.0, 1.0, tick + 1, "s2")  # back in s2, the same action
        tick += 2
    assert blocked == [None] * DETOUR_FREE + [1, 2, "end"]
    assert s.ended.end.status == "unreachable" and s.ended.end.unreachable == ("s3",)


def test_a_detour_counts_per_robot_and_a_waiting_robot_pushed_aside_never(world):
    """Robots 1 and 3 each run into s2 on their way to d12 twice (four times in all, one
    key each: nothing counts); robot 2, waiting, is pushed into d23 three times."""
    s = started(world, 3)
    tick = 2
    for robot, target, into, at in ((1, "d12", "s2", (4.8, 1.0)), (3, "d12", "s2", (4.8, 3.0)),
                                    (1, "d12", "s2", (4.8, 1.0)), (3, "d12", "s2", (4.8, 3.0)),
                                    (2, "", "d23", (7.9, 2.0)), (2, "", "d23", (7.9, 2.0)),
                                    (2, "", "d23", (7.9, 2.0))):
        v0, x0, y0 = START[robot]
        assert _moved(s, robot, "vertex", into, *at, tick, target)
        assert _moved(s, robot, "done", v0, x0, y0, tick + 1, v0)
        tick += 2
    assert s.failures == {} and s.current.input.blocked == () and not s.drops["event_bad_target"]


def test_a_crossing_restores_an_edge_until_it_failed_max_tries_times(world):
    s = started(world, 1)
    tick = 2
    for _ in range(MAX_TRIES // (TRIES - 1)):
        for _ in range(TRIES - 1):
            _timeout(s, 1, "d12", tick)
            tick += 1
        s.on_pose(pose(1, vertex="d12", x=3.9, y=2.0, tick=tick), 0.0, 1)  # seen crossing
        s.on_pose(pose(1, tick=tick + 1), 0.0, 1)
        tick += 2
        if s.tries[("s1", "d12")] < MAX_TRIES:
            assert s.failures.get(("s1", "d12"), 0) == 0
    assert s.tries[("s1", "d12")] == MAX_TRIES and s.failures[("s1", "d12")] == TRIES - 1


def test_a_closed_door_seen_with_a_robot_in_it_is_a_robot_not_a_closed_door(world):
    s = started(world, 2)
    cur = s.current.input
    s.on_pose(pose(2, vertex="d12", x=4.1, y=2.0, tick=2), 0.0, 2)  # robot 2 in the door
    s.on_pose(pose(1, x=3.2, y=2.0, tick=2), 0.0, 1)  # robot 1 in front of it
    ev = Event(sender="1", robot=1, epoch=1, stage=cur.stage, event="failed", vertex="s1",
               x_um=qpos(3.2), y_um=qpos(2.0), reason="door closed", door="d12", tick=2,
               target="d12")
    nxt = stages(s.on_event(ev, 0.0, 1))[0].input
    assert dict(nxt.beliefs)["d12"] == dict(cur.beliefs)["d12"]
    assert nxt.blocked == (("s1", "d12", 1),)
    # with the door empty the same report lowers the belief
    s.on_pose(pose(2, vertex="s2", x=6.0, y=1.0, tick=3), 0.0, 2)
    s.on_pose(pose(1, x=3.2, y=2.0, tick=3), 0.0, 1)
    ev = dataclasses.replace(ev, stage=nxt.stage, tick=3)
    nxt2 = stages(s.on_event(ev, 0.0, 1))[0].input
    assert dict(nxt2.beliefs)["d12"] < dict(nxt.beliefs)["d12"]


def test_an_event_stage_waits_for_every_members_pose_of_its_tick(world):
    s = started(world, 2)
    cur = s.current.input
    s.on_pose(pose(1, tick=5, x=1.5), 0.0, 1)
    ev = Event(sender="1", robot=1, epoch=1, stage=cur.stage, event="done", vertex="s1",
               x_um=qpos(1.5), y_um=qpos(1.0), tick=5, target="s1")
    assert stages(s.on_event(ev, 0.0, 1)) == []  # robot 2's pose is of tick 1
    s.on_pose(pose(2, tick=4, x=5.4), 0.0, 2)
    assert s.current.input is cur
    out = stages(s.on_pose(pose(2, tick=5, x=5.5), 0.0, 2))
    assert len(out) == 1 and out[0].tick == 5
    assert out[0].input.members[1].position[0] == pytest.approx(5.5)
