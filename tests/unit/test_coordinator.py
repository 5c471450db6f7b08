"""The coordinator's pure state machine and its stage log (no Zenoh, no clock)."""

from __future__ import annotations

import json

import pytest

from shared.wire.stagelog import StageLog, replay
from coordinator.state import (COMPLETE, HOLD_WAIT_S, POSE_MAX_AGE, UNREACHABLE,
                               CoordinatorState, NewStage, Report, RunEnd)
from shared.wire.messages import Event, Held, Pose, Status
from shared.core.quant import qpos
from shared.core.stage import StageInput, solution_digest
from shared.core.worldfile import load_world, parse_world

pytestmark = pytest.mark.timeout(30)

# Three rooms in a row: s1 -d12- s2 -d23- s3; robots 1 and 3 start in s1, robot 2 in s2.
TINY = {
    "format": "nashteam-world", "version": 1, "name": "coord-tiny",
    "workspace": {"width": 12.0, "height": 4.0},
    "parameters": {"a": 1.0, "R": 10.0, "door_radius": 0.5, "robot_diameter": 0.4},
    "sectors": [
        {"id": "s1", "rect": [0, 0, 4, 4]},
        {"id": "s2", "rect": [4, 0, 8, 4]},
        {"id": "s3", "rect": [8, 0, 12, 4]},
    ],
    "doors": [
        {"id": "d12", "centre": [4, 2], "open_probability": 0.9, "sectors": ["s1", "s2"]},
        {"id": "d23", "centre": [8, 2], "open_probability": 0.5, "sectors": ["s2", "s3"]},
    ],
    "robots": [
        {"id": 1, "start": "s1", "position": [1.0, 1.0]},
        {"id": 2, "start": "s2", "position": [5.0, 1.0]},
        {"id": 3, "start": "s1", "position": [2.0, 3.0]},
    ],
    "goal": "all",
}
START = {1: ("s1", 1.0, 1.0), 2: ("s2", 5.0, 1.0), 3: ("s1", 2.0, 3.0)}


@pytest.fixture
def world():
    return parse_world(json.dumps(TINY), "tiny")


def pose(r, vertex=None, x=None, y=None, tick=1, t=None):
    v0, x0, y0 = START[r]
    return Pose(sender="worldsim", robot=r, t=tick * 0.05 if t is None else t, tick=tick,
                x=x0 if x is None else x, y=y0 if y is None else y, theta=0.0,
                vertex=v0 if vertex is None else vertex)


def event(r, stage, kind="done", vertex="s1", epoch=1, door="", x=1.5, y=1.5, sender=None):
    return Event(sender=str(r) if sender is None else sender, robot=r, epoch=epoch, stage=stage,
                 event=kind, vertex=vertex, x_um=qpos(x), y_um=qpos(y), door=door)


def status(r, st: StageInput, input_digest=None, sol="s", **kw):
    return Status(sender=str(r), robot=r, epoch=st.epoch, stage=st.stage, vertex="s1",
                  action="W()", input_digest=st.digest() if input_digest is None else input_digest,
                  solution_digest=sol, visited=(), **kw)


def stages(outs):
    return [o for o in outs if isinstance(o, NewStage)]


def started(world, robots=2, **kw):
    """A state at stage 1 with the first `robots` robots alive and posed."""
    s = CoordinatorState(world, "t", robots, **kw)
    s.on_worldsim(True, 0.0)
    outs = []
    for r in range(1, robots + 1):
        outs += s.on_join(str(r), 0.0)
        outs += s.on_pose(pose(r), 0.0, r)
    assert len(stages(outs)) == 1
    return s


def _join_at_starts(s, w):
    """Every robot of world w joins and reports its start pose; the state's outputs."""
    outs = []
    for r in w.robots:
        outs += s.on_join(str(r.id), 0.0)
        outs += s.on_pose(Pose("worldsim", r.id, 0.0, 0, r.position.x, r.position.y, 0.0,
                               r.sector), 0.0, r.id)
    return outs


# ---- stage 1 ----------------------------------------------------------------

def test_stage_one_waits_for_every_expected_robot_with_a_pose_and_worldsim(world):
    s = CoordinatorState(world, "t", 2)
    assert s.on_join("1", 0.0) == [] and s.on_pose(pose(1), 0.0, 1) == []
    assert s.on_join("2", 0.0) == []
    assert s.on_join("99", 0.0) == [] and s.on_join("abc", 0.0) == []  # not world robots
    assert s.on_pose(pose(2), 0.0, 2) == []  # worldsim not alive yet
    outs = s.on_worldsim(True, 0.1)
    (ns,) = stages(outs)
    si = ns.input
    assert (ns.reason, si.epoch, si.stage, si.team) == ("start", 1, 1, "t")
    assert [m.robot for m in si.members] == [1, 2]
    assert si.members[0].x_um == qpos(1.0) and si.members[1].vertex == "s2"
    assert si.visited == ("s1", "s2") and si.goal == ("s1", "s2", "s3")
    assert si.beliefs == (("d12", 900_000), ("d23", 500_000))
    assert ns.tick == 1 and ns.digest == si.digest()
    assert s.drops["agent_unknown_id"] == 2 and set(s.ignored_ids) == {"99", "abc"}


def test_an_unexpected_world_robot_does_not_hold_stage_one_back_but_joins_it(world):
    s = CoordinatorState(world, "t", 2)
    s.on_worldsim(True, 0.0)
    s.on_join("3", 0.0)
    s.on_pose(pose(3), 0.0, 3)
    s.on_join("1", 0.0)
    s.on_pose(pose(1), 0.0, 1)
    s.on_join("2", 0.0)
    (ns,) = stages(s.on_pose(pose(2), 0.0, 2))
    assert [m.robot for m in ns.input.members] == [1, 2, 3]


def test_a_robot_that_never_comes_holds_stage_one_only_for_the_start_wait(world):
    """An agent that died while starting must not hold the team forever: after the start
    wait the first stage forms with the robots that are here (the absent one, posed by
    worldsim, is a body), and it joins with a stage of its own when it comes."""
    s = CoordinatorState(world, "t", 3, start_wait=5.0, now=100.0)
    s.on_worldsim(True, 100.0)
    for r in (1, 2, 3):
        s.on_pose(pose(r), 100.0, r)
    assert s.on_join("1", 100.0) == [] and s.on_join("3", 100.0) == []
    assert s.on_tick(104.9) == [] and s.missing_at_start == ()
    (ns,) = stages(s.on_tick(105.0))
    assert ns.reason == "start" and [m.robot for m in ns.input.members] == [1, 3]
    assert [b.robot for b in ns.input.bodies] == [2] and s.missing_at_start == (2,)
    (nj,) = stages(s.on_join("2", 130.0))
    assert nj.reason == "join" and [m.robot for m in nj.input.members] == [1, 2, 3]
    assert nj.input.bodies == ()


def test_the_start_wait_never_forms_a_stage_without_members(world):
    s = CoordinatorState(world, "t", 2, start_wait=1.0, now=0.0)
    s.on_worldsim(True, 0.0)
    s.on_pose(pose(1), 0.0, 1)  # posed, but its agent is not here
    assert s.on_tick(50.0) == []
    s.on_join("2", 50.0)
    (ns,) = stages(s.on_pose(pose(2), 50.1, 2))
    assert [m.robot for m in ns.input.members] == [2] and s.missing_at_start == (1,)


# ---- events -----------------------------------------------------------------

def test_first_finisher_wins_and_late_duplicate_future_foreign_events_are_counted(world):
    s = started(world)
    (ns,) = stages(s.on_event(event(1, 1, "done", vertex="s1", x=3.0, y=2.5), 1.0, 1))
    si = ns.input
    assert (ns.reason, si.stage) == ("done", 2)
    # the sender where worldsim's pose of the event's tick has it, not where it claims to be
    assert si.members[0].x_um == qpos(1.0) and si.members[0].y_um == qpos(1.0)
    assert si.members[1].x_um == qpos(5.0)  # the others' latest pose
    assert s.on_event(event(2, 1, vertex="s2"), 1.1, 2) == []  # lost the race: stale
    assert s.on_event(event(1, 1), 1.2, 1) == []  # same event again: duplicate
    assert s.on_event(event(1, 9), 1.3, 1) == []  # a stage never sent: future
    assert s.on_event(event(1, 1, epoch=2), 1.3, 1) == []  # a newer epoch: future
    assert s.on_event(event(1, 2), 1.4, 2) == []  # key names robot 2: foreign
    assert s.on_event(event(3, 2), 1.5, 3) == []  # robot 3 is no member
    assert s.drops == {"event_stale": 1, "event_duplicate": 1, "event_future": 2,
                       "event_foreign": 1, "event_not_member": 1}
    assert s.current.input.stage == 2
    s.on_pose(pose(2, vertex="d23", x=7.8, y=2.0, tick=2), 1.9, 2)  # the evidence first
    (ns3,) = stages(s.on_event(event(2, 2, "vertex", vertex="d23"), 2.0, 2))
    assert ns3.reason == "vertex" and ns3.input.stage == 3
    assert s.reasons == {"start": 1, "done": 1, "vertex": 1}


def test_events_before_stage_one_are_ignored(world):
    s = CoordinatorState(world, "t", 2)
    s.on_join("1", 0.0)
    assert s.on_event(event(1, 1), 0.0, 1) == []
    assert s.drops["event_future"] == 1


# ---- membership ---------------------------------------------------------------

def test_leave_and_join_restage_and_a_joiner_waits_for_its_pose(world):
    s = started(world)
    (ns,) = stages(s.on_leave("2", 1.0))
    assert ns.reason == "leave" and [m.robot for m in ns.input.members] == [1]
    assert s.on_leave("2", 1.1) == []  # already gone
    assert s.on_join("3", 1.2) == []  # no pose yet
    (nj,) = stages(s.on_pose(pose(3, tick=7), 1.3, 3))
    assert nj.reason == "join" and [m.robot for m in nj.input.members] == [1, 3]
    assert nj.tick == 7
    (nr,) = stages(s.on_join("2", 1.4))  # back, with its last pose
    assert nr.reason == "join" and [m.robot for m in nr.input.members] == [1, 2, 3]
    assert [o.input.stage for o in (ns, nj, nr)] == [2, 3, 4]


def test_no_members_means_no_stage_and_no_end_until_someone_joins(world):
    s = started(world)
    assert s.on_leave("1", 1.0)  # stage 2 with robot 2
    assert s.on_leave("2", 1.1) == []
    assert s.ended is None
    (ns,) = stages(s.on_join("1", 2.0))
    assert [m.robot for m in ns.input.members] == [1]


# ---- visited and the end --------------------------------------------------------

def test_visited_grows_from_members_poses_only(world):
    s = started(world)
    assert s.on_pose(pose(3, vertex="s3", x=9, y=1), 1.0, 3) == []  # robot 3 not alive
    assert "s3" not in s.visited
    assert s.on_pose(pose(1, vertex="d12", x=4, y=2, tick=2), 1.0, 1) == []  # a door: not a goal
    assert s.visited == {"s1", "s2"}
    assert s.on_pose(pose(1, vertex="s9"), 1.0, 1) == []  # unknown vertex
    assert s.on_pose(pose(2), 1.0, 1) == []  # key names another robot
    assert s.drops["pose_bad_vertex"] == 1 and s.drops["pose_foreign"] == 1


def test_end_complete_when_visited_covers_the_goal(world):
    s = started(world)
    outs = s.on_pose(pose(2, vertex="s3", x=9.0, y=1.0, tick=40, t=2.0), 1.0, 2)
    (end,) = [o for o in outs if isinstance(o, RunEnd)]
    e = end.end
    assert (e.status, e.epoch, e.stage, e.visited, e.unreachable) == (
        COMPLETE, 1, 1, ("s1", "s2", "s3"), ())
    assert s.ended is end and s.t_last == 2.0
    assert s.on_event(event(1, 1), 1.1, 1) == [] and s.on_leave("1", 1.2) == []


def test_end_unreachable_when_a_failed_door_belief_drops_to_zero(world):
    s = started(world)
    n = 1
    s.on_pose(pose(2, x=7.0, y=2.0, tick=2), 0.5, 2)  # in front of d23: evidence for it
    for want in (125_000, 31_250):
        n += 1
        (ns,) = stages(s.on_event(event(2, n - 1, "failed", vertex="s2", door="d23"), n, 2))
        assert ns.reason == "failed" and dict(ns.input.beliefs)["d23"] == want
    outs = s.on_event(event(2, n, "failed", vertex="s2", door="d23"), 9.0, 2)  # 0.0078 < 0.01
    (end,) = outs
    assert isinstance(end, RunEnd)
    assert end.end.status == UNREACHABLE and end.end.unreachable == ("s3",)
    assert s.beliefs["d23"] == 0 and s.beliefs["d12"] == 900_000


def test_failed_naming_an_unknown_door_still_restages(world):
    s = started(world)
    (ns,) = stages(s.on_event(event(1, 1, "failed", door="nope"), 1.0, 1))
    assert ns.input.beliefs == (("d12", 900_000), ("d23", 500_000))
    assert s.drops["event_unknown_door"] == 1


def test_paper_office_stage_one_matches_the_initial_stage_input():
    w = load_world("paper-office")
    s = CoordinatorState(w, "default", 3)
    s.on_worldsim(True, 0.0)
    outs = _join_at_starts(s, w)
    (ns,) = stages(outs)
    assert ns.input == StageInput.initial(w, team="default", epoch=1, stage=1)
    assert ns.input.digest() == StageInput.initial(w, team="default", epoch=1, stage=1).digest()


# ---- digests --------------------------------------------------------------------

def test_digest_disagreements_are_detected_and_recorded(world):
    s = started(world)
    si = s.current.input
    sol = solution_digest(si.digest(), (1, 2), ("W()", "W()"))
    assert s.on_status(status(1, si, sol=sol, distance=1.5, energy=2.0, plan_ms=3.0), 1.0, 1) == []
    assert s.on_status(status(2, si, sol=sol), 1.0, 2) == []
    assert s.disagreements == []
    assert (s.robots[1].distance, s.robots[1].energy, s.robots[1].plan_ms) == (1.5, 2.0, 3.0)
    (ns,) = stages(s.on_event(event(1, 1), 2.0, 1))
    si2 = ns.input
    (rep,) = s.on_status(status(1, si2, input_digest="bad", sol="x"), 2.1, 1)
    assert isinstance(rep, Report) and rep.detail["kind"] == "input"
    assert rep.detail["stage"] == 2 and rep.detail["robots"] == [1]
    (rep2,) = s.on_status(status(2, si2, sol="y"), 2.2, 2)
    assert rep2.detail["kind"] == "solution" and rep2.detail["digests"] == {"x": [1], "y": [2]}
    assert [d["kind"] for d in s.disagreements] == ["input", "solution"]
    assert s.on_status(status(1, si, input_digest="old"), 2.3, 1) == []  # old stage: not checked
    assert s.on_status(status(1, si2), 2.4, 2) == []  # foreign
    assert s.drops["status_foreign"] == 1


# ---- restart ----------------------------------------------------------------------

class _Rp:
    def __init__(self, epoch, stage, visited, beliefs, ended=False):
        self.epoch, self.stage, self.visited, self.beliefs = epoch, stage, visited, beliefs
        self.records, self.ended = [{"type": "stage"}], ended


def test_resume_continues_ids_keeps_visited_and_holds_until_released(world):
    s = CoordinatorState.resume(world, "t", 2, _Rp(3, 17, ("s1", "s2"), {"d23": 125_000}), 0.0,
                                settle=0.5)
    assert (s.epoch, s.next_stage, s.restart, s.held) == (4, 18, True, True)
    s.on_worldsim(True, 0.0)
    s.on_join("1", 0.0)
    assert s.on_pose(pose(1), 0.1, 1) == []  # held
    s.merge_visited(["s3x", 7, "s1"])  # junk ignored
    s.release()
    assert s.on_tick(0.2) == []  # settling
    (ns,) = stages(s.on_tick(0.6))  # robot 2 never came back: only robot 1
    assert (ns.reason, ns.input.epoch, ns.input.stage) == ("restart", 4, 18)
    assert [m.robot for m in ns.input.members] == [1]
    assert dict(ns.input.beliefs)["d23"] == 125_000


def test_a_restart_waits_for_an_alive_robots_pose_only_for_the_start_wait(world):
    """After a restart every alive member needs a pose; one whose robot never gets one
    (its pose source is down) holds the team only for the start wait."""
    s = CoordinatorState.resume(world, "t", 2, _Rp(3, 17, ("s1",), {}), 0.0, settle=0.5,
                                start_wait=5.0)
    s.on_worldsim(True, 0.0)
    s.on_join("1", 0.0)
    s.on_join("2", 0.0)
    s.on_pose(pose(1), 0.1, 1)
    s.release()
    assert s.on_tick(1.0) == [] and s.on_tick(4.9) == []
    (ns,) = stages(s.on_tick(5.0))
    assert ns.reason == "restart" and [m.robot for m in ns.input.members] == [1]


def test_a_fresh_start_takes_no_visited_claims_from_agents(tmp_path):
    """Agents are asked for their state on every start (the stage they hold), but what one
    holds from before a fresh run is no claim of this run: only after a restart are claims
    merged."""
    import threading

    from coordinator.node import _WORLD, Coordinator, CoordinatorConfig
    from shared.wire.transport import ZenohArgs

    w = load_world("paper-office")
    c = Coordinator(CoordinatorConfig(w, ZenohArgs(team="t"), tmp_path / "stages.log",
                                      tmp_path / "summary.json"), threading.Event())
    c.log.close()
    g = sorted(w.goal)
    c._claims = {1: [g[0], g[1]]}
    c._queried.add(_WORLD)
    c._entered = None
    c._merge_claims(0.0)
    assert not c.state.visited & {g[0], g[1]} and not c._claims


def test_resume_after_an_ended_run_starts_afresh_with_monotonic_ids(world):
    s = CoordinatorState.resume(world, "t", 2, _Rp(2, 9, ("s1", "s2", "s3"), {"d23": 0}, True), 0.0)
    assert (s.epoch, s.next_stage, s.restart, s.held) == (3, 10, False, False)
    assert s.visited == set() and s.beliefs["d23"] == 500_000


def test_merge_visited_from_agents_can_complete_the_run(world):
    s = started(world)
    (end,) = s.merge_visited(["s3"])
    assert end.end.status == COMPLETE


# ---- the stage log ------------------------------------------------------------------

def _si(world, epoch, stage, visited=("s1",), d23=500_000):
    base = StageInput.initial(world, team="t", epoch=epoch, stage=stage)
    return StageInput(base.team, epoch, stage, base.world, base.members, tuple(visited), base.goal,
                      (("d12", 900_000), ("d23", d23)))


def test_log_appends_and_replays(tmp_path, world):
    p = tmp_path / "sub" / "stages.log"
    assert replay(p).epoch == 0 and replay(p).records == []
    with StageLog(p) as log:
        log.append_stage(_si(world, 1, 1), "start", 0)
        log.append_stage(_si(world, 1, 2, ("s1", "s2"), 125_000), "failed", 40)
    rp = replay(p)
    assert (rp.epoch, rp.stage, rp.visited, rp.ended, rp.warnings) == (1, 2, ("s1", "s2"), False, [])
    assert rp.beliefs == {"d12": 900_000, "d23": 125_000}
    assert [r["reason"] for r in rp.records] == ["start", "failed"]
    assert StageInput.decode(rp.records[1]["input"]).digest() == rp.records[1]["digest"]
    with StageLog(p) as log:
        log.append_end(1, 2, "complete", ("s1", "s2", "s3"), ())
    rp = replay(p)
    assert rp.ended and rp.visited == ("s1", "s2", "s3") and rp.stages == 2


@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip", "short-header"])
def test_log_skips_a_corrupt_tail_with_a_warning_and_reopening_cuts_it(tmp_path, world, damage):
    p = tmp_path / "stages.log"
    with StageLog(p) as log:
        log.append_stage(_si(world, 1, 1), "start", 0)
        good = p.stat().st_size
        log.append_stage(_si(world, 1, 2, ("s1", "s2")), "done", 5)
    data = p.read_bytes()
    if damage == "truncate":
        data = data[:-7]
    elif damage == "garbage":
        data = data + b"\xff\x00\x00\x10garbage"
        good = len(data) - 11
    elif damage == "flip":
        data = data[:-3] + bytes([data[-3] ^ 0x55]) + data[-2:]
    else:
        data = data + b"\x00\x01"
        good = len(data) - 2
    p.write_bytes(data)
    rp = replay(p)
    assert len(rp.warnings) == 1 and rp.good_bytes == good
    with StageLog(p) as log:  # cuts the bad tail, appends after the good prefix
        assert p.stat().st_size == good
        log.append_stage(_si(world, 2, 9), "restart", 7)
    rp2 = replay(p)
    assert rp2.warnings == [] and (rp2.epoch, rp2.stage) == (2, 9)


def test_log_replay_gives_monotonic_ids_across_restarts(tmp_path, world):
    p = tmp_path / "stages.log"
    ids = []
    for _ in range(3):
        with StageLog(p) as log:
            s = CoordinatorState.resume(world, "t", 2, log.replayed, 0.0, settle=0.0)
            s.release()
            outs = s.on_worldsim(True, 0.0)
            for r in (1, 2):
                outs += s.on_join(str(r), 0.0)
            for r in (1, 2):
                outs += s.on_pose(pose(r), 0.0, r)
            outs += s.on_tick(1.0)
            outs += s.on_event(event(1, s.next_stage - 1, epoch=s.epoch), 1.0, 1)
            for o in stages(outs):
                log.append_stage(o.input, o.reason, o.tick)
                ids.append((o.input.epoch, o.input.stage, o.reason))
    assert ids == [(1, 1, "start"), (1, 2, "done"), (2, 3, "restart"), (2, 4, "done"),
                   (3, 5, "restart"), (3, 6, "done")]
    assert ids == sorted(ids)


def test_bundled_tiny_world_ends_unreachable_once_both_doors_to_r1_are_known_closed():
    w = load_world("tiny")
    s = CoordinatorState(w, "t", 2)
    s.on_worldsim(True, 0.0)
    outs = _join_at_starts(s, w)
    assert len(stages(outs)) == 1 and s.visited == {"c1", "r2"}
    s.on_pose(Pose("worldsim", 1, 1.0, 20, 5.0, 1.0, 0.0, "c2"), 1.0, 1)
    assert s.visited == {"c1", "r2", "c2"} and s.ended is None
    last = []
    # robot 1 in front of each door it reports closed (the poses' evidence for that door)
    at = {"d1-3": ("c1", 2.0, 1.2), "d1-2": ("r2", 4.8, 4.0)}
    for k, door in enumerate(("d1-3",) * 4 + ("d1-2",) * 4):
        assert s.ended is None
        v, x, y = at[door]
        s.on_pose(Pose("worldsim", 1, 1.0 + k, 21 + k, x, y, 0.0, v), 1.5, 1)
        last = s.on_event(event(1, s.current.input.stage, "failed", vertex=v, door=door,
                                x=x, y=y), 2.0, 1)
    (end,) = last
    assert end.end.status == UNREACHABLE and end.end.unreachable == ("r1",)
    assert s.beliefs["d1-3"] == 0 and s.beliefs["d1-2"] == 0 and s.beliefs["d2-4"] == 500_000


# ---- evidence, not claims ---------------------------------------------------------

def _ev(r, stage, kind, vertex, tick, door="", x=1.0, y=1.0):
    return Event(sender=str(r), robot=r, epoch=1, stage=stage, event=kind, vertex=vertex,
                 x_um=qpos(x), y_um=qpos(y), door=door, tick=tick)


def test_an_event_claiming_a_vertex_the_poses_do_not_show_is_dropped_and_visits_nothing(world):
    s = started(world)
    # robot 1's pose says s1 at tick 1; it claims to be done in s3, which nobody entered
    for k in range(6):
        assert s.on_event(_ev(1, 1, "done", "s3", 1), 1.0 + k, 1) == []
    assert s.visited == {"s1", "s2"} and s.current.input.stage == 1 and s.ended is None
    assert s.drops["event_vertex_mismatch"] == 6  # each one sent, counted
    # the truth at that tick goes through, placed at its pose
    (ns,) = stages(s.on_event(_ev(1, 1, "vertex", "s1", 1, x=3.3, y=3.3), 2.0, 1))
    assert ns.input.members[0].x_um == qpos(1.0) and s.visited == {"s1", "s2"}


def test_an_event_is_checked_against_the_pose_of_its_own_tick(world):
    s = started(world)
    s.on_pose(pose(1, vertex="d12", x=3.9, y=2.0, tick=2), 0.5, 1)
    s.on_pose(pose(2, tick=2), 0.5, 2)
    s.on_pose(pose(1, vertex="s2", x=4.6, y=2.0, tick=3), 0.6, 1)
    s.on_pose(pose(2, tick=3), 0.6, 2)
    assert s.on_event(_ev(1, 1, "done", "s2", 2), 1.0, 1) == []  # at tick 2 it was in d12
    assert s.drops["event_vertex_mismatch"] == 1
    assert s.on_event(_ev(1, 1, "failed", "s1", 99), 1.0, 1) == []  # a tick not yet posed: waits
    assert s._deferred is not None
    s.on_pose(pose(2, tick=99), 1.1, 2)
    assert s.on_pose(pose(1, vertex="s2", x=4.6, y=2.0, tick=99), 1.2, 1) == []
    assert s.drops["event_vertex_mismatch"] == 2 and s._deferred is None
    (ns,) = stages(s.on_event(_ev(1, 1, "done", "d12", 2), 1.3, 1))
    assert ns.input.members[0].vertex == "d12" and ns.input.members[0].x_um == qpos(3.9)


def test_an_event_for_a_tick_without_a_pose_is_dropped(world):
    s = started(world)
    s.on_pose(pose(1, tick=500), 0.5, 1)
    s.on_pose(pose(2, tick=500), 0.5, 2)
    # robot 1 was posed at ticks 1 and 500: none at this tick or up to POSE_MAX_AGE before it
    assert s.on_event(_ev(1, 1, "done", "s1", 2 + POSE_MAX_AGE), 1.0, 1) == []
    assert s.drops["event_no_evidence"] == 1 and s.current.input.stage == 1


def test_an_event_takes_the_newest_pose_of_its_tick_or_at_most_pose_max_age_before(world):
    """A real robot's pose source stamps its own ticks: the newest pose at or before the
    event's tick speaks for it, if it is at most POSE_MAX_AGE ticks older; in simulation
    every tick has a pose, and that one is taken; a later pose is never evidence."""
    s = started(world)  # robot 1 in s1 at tick 1
    s.on_pose(pose(1, vertex="d12", x=3.9, y=2.0, tick=40), 0.2, 1)
    s.on_pose(pose(1, vertex="s2", x=4.6, y=2.0, tick=47), 0.3, 1)
    s.on_pose(pose(1, vertex="d12", x=3.9, y=2.0, tick=60), 0.4, 1)
    assert s._pose_at(1, 47).vertex == "s2"  # its own tick
    assert s._pose_at(1, 46).vertex == "d12" and s._pose_at(1, 46).tick == 40  # 6 before
    assert s._pose_at(1, 40 + POSE_MAX_AGE).tick == 47
    assert s._pose_at(1, 47 + POSE_MAX_AGE).tick == 47  # the oldest that still speaks
    assert s._pose_at(1, 48 + POSE_MAX_AGE) is None  # tick 60's pose is later: not evidence
    assert s._pose_at(1, 2 + POSE_MAX_AGE) is None  # only tick 1's before it: too old
    assert s._pose_at(1, 0) is None and s._pose_at(1, -1).tick == 60
    for t in range(61, 80):  # simulation: a pose every tick, the exact one is taken
        s.on_pose(pose(1, tick=t, vertex="s1" if t % 2 else "d12", x=3.0, y=2.0), 0.5, 1)
    assert all(s._pose_at(1, t).tick == t for t in range(61, 80))
    s.on_pose(pose(2, tick=80), 0.6, 2)
    s.on_pose(pose(1, tick=80, x=3.0, y=2.0), 0.6, 1)
    (ns,) = stages(s.on_event(_ev(1, 1, "done", "s2", 47 + POSE_MAX_AGE), 1.0, 1))
    assert ns.input.members[0].vertex == "s2" and ns.input.members[0].x_um == qpos(4.6)


def test_a_door_reported_closed_from_afar_is_no_evidence_for_that_door(world):
    s = started(world)
    # robot 1 stands in s1 at (1, 1); d23 is 7 m away, in s2/s3
    (ns,) = stages(s.on_event(_ev(1, 1, "failed", "s1", 1, door="d23"), 1.0, 1))
    assert s.beliefs["d23"] == 500_000 and dict(ns.input.beliefs)["d23"] == 500_000
    assert s.drops["event_door_far"] == 1
    # in front of d12, the same report is evidence for d12
    s.on_pose(pose(1, x=3.2, y=2.0, tick=2), 1.1, 1)
    s.on_pose(pose(2, tick=2), 1.1, 2)
    (ns,) = stages(s.on_event(_ev(1, 2, "failed", "s1", 2, door="d12"), 1.2, 1))
    assert dict(ns.input.beliefs)["d12"] == 225_000


def test_outsiders_ids_and_remembered_events_stay_bounded(world):
    from coordinator.state import IGNORED_MAX, SEEN_MAX

    s = started(world)
    for k in range(IGNORED_MAX + 500):
        s.on_join(f"x{k}", 1.0)
    assert len(s.ignored_ids) == IGNORED_MAX + 1 and s.ignored_ids["(others)"] == 500
    assert s.drops["agent_unknown_id"] == IGNORED_MAX + 500
    for k in range(SEEN_MAX + 100):  # stale events of many old stages
        s.on_event(_ev(1, 0, "done", "s1", -1) if k % 2 else
                   Event("1", 1, 0, k + 1, "done", "s1", 0, 0), 1.0, 1)
    assert len(s._seen_events) <= SEEN_MAX


def test_a_restart_takes_the_agents_visited_claims_only_where_worldsim_saw_them(tmp_path):
    """After a restart without its log, the agents' visited sets are claims: a sector
    counts only where worldsim saw a robot enter it; the rest are dropped and counted."""
    import threading

    from coordinator.node import _WORLD, Coordinator, CoordinatorConfig
    from shared.wire.transport import ZenohArgs

    w = load_world("paper-office")
    c = Coordinator(CoordinatorConfig(w, ZenohArgs(team="t"), tmp_path / "stages.log",
                                      tmp_path / "summary.json"), threading.Event())
    c.log.close()
    assert c.state.adopt_epoch(1, 9)  # an agent holds 1.9: the log was lost
    g = sorted(w.goal)
    c._claims = {1: [g[0], g[1]], 2: [g[2]]}
    c._merge_claims(0.0)  # worldsim has not answered yet: nothing is taken
    assert not c.state.visited & set(g[:3]) and c._claims
    c._queried.add(_WORLD)
    c._entered = {g[0], g[2]}
    c._merge_claims(0.0)
    assert set(g[:3]) & c.state.visited == {g[0], g[2]}
    assert c.drops.snapshot().get("visited_unconfirmed") == 1 and not c._claims


def test_under_route_a_quiet_stage_carries_the_routes_every_member_reported(world):
    s = started(world, planner="route")
    st1 = s.current.input
    assert s.on_status(status(1, st1, route=("s3",)), 0.5, 1) == []
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    # robot 1 reached the door (no visit): the stage waits for robot 2's route
    assert stages(s.on_event(event(1, 1, "done", vertex="d12", x=3.6, y=2.0), 1.0, 1)) == []
    assert stages(s.on_tick(1.5)) == []
    (ns,) = stages(s.on_status(status(2, st1), 1.6, 2))  # robot 2's route: none
    assert [(m.came_from, m.route) for m in ns.input.members] == [("s1", ("s3",)), ("", ())]
    # the next one: nobody reports; formed when the wait is over, carrying no routes
    s.on_pose(pose(1, vertex="s1", x=3.4, y=2.0, tick=3), 1.9, 1)
    assert stages(s.on_event(event(1, 2, "done", vertex="s1", x=3.4, y=2.0), 2.0, 1)) == []
    assert stages(s.on_tick(2.9)) == []
    (ns3,) = stages(s.on_tick(3.05))
    assert ns3.input.members[0].came_from == "d12"
    assert all(m.route == () for m in ns3.input.members)


def test_a_status_for_another_input_carries_no_route(world):
    s = started(world, planner="route")
    st1 = s.current.input
    s.on_status(status(1, st1, input_digest="f" * 64, route=("s3",)), 0.5, 1)
    s.on_status(status(2, st1), 0.5, 2)
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    assert stages(s.on_event(event(1, 1, "done", vertex="d12", x=3.6, y=2.0), 1.0, 1)) == []
    (ns,) = stages(s.on_tick(2.1))
    assert all(m.route == () for m in ns.input.members)


def test_under_route_every_member_but_the_sender_carries_its_operator_in_progress(world):
    s = started(world, planner="route")
    st1 = s.current.input
    s.on_status(status(1, st1, route=("s3",), doing="FD d12"), 0.5, 1)
    s.on_status(status(2, st1, doing="FD d23"), 0.5, 2)
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    (ns,) = stages(s.on_event(event(1, 1, "done", vertex="d12", x=3.6, y=2.0), 1.0, 1))
    assert [m.doing for m in ns.input.members] == ["", "FD d23"]  # robot 1 finished
    other = started(world)  # the other planners' stages are as before
    other.on_status(status(2, other.current.input, doing="FD d23"), 0.5, 2)
    other.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    (ns2,) = stages(other.on_event(event(1, 1, "done", vertex="d12", x=3.6, y=2.0), 1.0, 1))
    assert all(m.doing == "" and m.route == () for m in ns2.input.members)


def test_an_event_the_poses_do_not_back_never_hides_one_they_do(world):
    """Under `route` events wait for routes; a second event arriving meanwhile whose
    vertex the poses do not show used to replace the first, and the stage was never formed."""
    s = started(world, planner="route")
    st1 = s.current.input
    s.on_status(status(1, st1), 0.5, 1)
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    assert stages(s.on_event(event(1, 1, "done", vertex="d12", x=3.6, y=2.0), 1.0, 1)) == []
    assert stages(s.on_event(event(2, 1, "done", vertex="d23", x=7.8, y=2.0), 1.1, 2)) == []
    (ns,) = stages(s.on_status(status(2, st1), 1.2, 2))
    assert ns.reason == "done" and ns.input.members[0].vertex == "d12"
    assert s.drops.get("event_vertex_mismatch", 0) == 0 and s.drops["event_stale"] == 1


def test_a_status_s_route_and_action_are_relayed_only_if_a_plan_could_have_them(world):
    s = started(world, planner="route")
    st1 = s.current.input
    s.on_status(status(1, st1, route=("s3", "s3"), doing="XX d12"), 0.5, 1)
    s.on_status(status(2, st1, route=("s1",), doing="GT nowhere"), 0.5, 2)  # s1 is visited
    assert s.robots[1].route[1:] == ((), "") and s.robots[2].route[1:] == ((), "")
    assert s.drops["status_bad_route"] == 2 and s.drops["status_bad_action"] == 2
    s.on_status(status(1, st1, route=("s3",), doing="FD d12"), 0.6, 1)
    assert s.robots[1].route[1:] == (("s3",), "FD d12")


def test_a_route_naming_a_sector_visited_after_its_stage_formed_is_no_bad_route():
    """A status is checked against the stage it is for: a member may report its route
    after the poses showed another robot entering a sector of it (honest, not counted)."""
    w = load_world("paper-office")
    s = CoordinatorState(w, "t", 3, planner="route")
    s.on_worldsim(True, 0.0)
    (ns,) = stages(_join_at_starts(s, w))
    st1 = ns.input
    left = [g for g in st1.goal if g not in st1.visited]
    r2 = w.robots[1]
    s.on_pose(Pose("worldsim", r2.id, 0.1, 2, r2.position.x, r2.position.y, 0.0, left[0]),
              0.4, r2.id)  # robot 2's pose in an unexplored sector: visited now
    assert left[0] in s.visited and s.ended is None
    s.on_status(status(1, st1, route=(left[0], left[1])), 0.5, 1)
    assert s.robots[1].route[1] == (left[0], left[1])
    assert s.drops.get("status_bad_route", 0) == 0


def _same_tick(world, order, holds=True):
    """Robot 1 done at door d12 and robot 2 failed at d23 ("door closed"), both at tick 2,
    their samples and worldsim's Held delivered in `order`; the stage they form."""
    s = started(world)
    s.holds = holds
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    s.on_pose(pose(2, vertex="s2", x=7.3, y=2.0, tick=2), 0.9, 2)
    samples = {
        1: lambda t: s.on_event(Event("1", 1, 1, 1, "done", "d12", qpos(3.6), qpos(2.0),
                                      tick=2), t, 1),
        2: lambda t: s.on_event(Event("2", 2, 1, 1, "failed", "s2", qpos(7.3), qpos(2.0),
                                      reason="door closed", door="d23", tick=2), t, 2),
        "held": lambda t: s.on_held(Held("worldsim", 2, (1, 2)), t),
    }
    outs = []
    for k, what in enumerate(order):
        outs += samples[what](1.0 + 0.01 * k)
    return s, stages(outs)


def test_the_events_of_one_tick_form_the_same_stage_whichever_comes_first(world):
    """Lockstep: worldsim says who holds a tick; the stage waits for all their events and
    is formed from the lowest robot id's, learning from the others (a door closed), so
    the run does not depend on which sample arrives first."""
    got = []
    for order in ((2, 1, "held"), ("held", 1, 2), (1, "held", 2), (2, "held", 1)):
        s, (ns,) = _same_tick(world, order)
        assert ns.reason == "done" and dict(ns.input.beliefs)["d23"] == 125_000
        assert s.drops.get("event_stale", 0) == 0
        got.append(ns.input.digest())
    assert len(set(got)) == 1
    s, partial = _same_tick(world, (2, 1))  # no word from worldsim yet: it waits
    assert partial == []
    (late,) = stages(s.on_tick(1.0 + HOLD_WAIT_S))  # but not for ever
    assert late.input.digest() == got[0] and s.drops["held_wait_over"] == 1


def test_an_event_naming_no_tick_does_not_cut_the_wait_for_a_ticks_holders(world):
    """An event without a tick (-1) among the waiting ones: the tick of the others still
    waits for worldsim's Held (it used to count as the earliest tick and end the wait)."""
    s = started(world)
    s.holds = True
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    s.on_pose(pose(2, vertex="s2", x=7.3, y=2.0, tick=2), 0.9, 2)
    assert stages(s.on_event(Event("2", 2, 1, 1, "failed", "s2", qpos(7.3), qpos(2.0),
                                   reason="door closed", door="d23", tick=2), 1.0, 2)) == []
    assert stages(s.on_event(Event("1", 1, 1, 1, "done", "s3", 0, 0), 1.01, 1)) == []
    (ns,) = stages(s.on_held(Held("worldsim", 2, (2,)), 1.02))
    assert ns.reason == "failed" and s.drops["event_vertex_mismatch"] == 1


def test_without_holds_the_first_event_of_a_tick_forms_the_stage_as_before(world):
    _, (a,) = _same_tick(world, (2, 1), holds=False)
    _, (b,) = _same_tick(world, (1, 2), holds=False)
    assert (a.reason, b.reason) == ("failed", "done") and a.input.digest() != b.input.digest()


def test_a_held_sample_not_from_worldsim_is_dropped(world):
    s = started(world)
    s.holds = True
    assert s.on_held(Held("2", 2, (1, 2)), 1.0) == [] and s.drops["held_foreign"] == 1


def test_no_stage_after_the_end_from_an_event_still_waiting_for_its_tick(world):
    """Lockstep with holds: an event waits for worldsim's Held of its tick while another
    robot's pose of that tick visits the last goal sector (the run is complete); the Held
    that follows must not form a stage after the end (it did in 1 of ~10 runs of the
    paper office: a last, bookkeeping stage 18)."""
    s = started(world)
    s.holds = True
    s.on_pose(pose(1, vertex="d12", x=3.6, y=2.0, tick=2), 0.9, 1)
    assert stages(s.on_event(Event("1", 1, 1, 1, "done", "d12", qpos(3.6), qpos(2.0),
                                   tick=2), 1.0, 1)) == []
    outs = s.on_pose(pose(2, vertex="s3", x=9.0, y=2.0, tick=2), 1.01, 2)
    assert [o.end.status for o in outs if isinstance(o, RunEnd)] == [COMPLETE]
    assert s.on_held(Held("worldsim", 2, (1,)), 1.02) == []
    assert s.on_tick(1.0 + 2 * HOLD_WAIT_S) == [] and s.next_stage == 2
