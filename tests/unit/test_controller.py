"""The behaviour-based controller on synthetic poses and ranges (no physics)."""

from __future__ import annotations

import math

import pytest

from agent.behaviours import (AVOID, COLLISION_STOP, DOOR, GOAL, PROFILES, STOP, WALL_FOLLOW,
                              Situation, arbitrate)
from agent.controller import Command, Controller, map_walls
from shared.core.actions import FD, GT, TD, WAIT, W, Action
from shared.core.model import Model
from shared.core.worldfile import load_world

WORLD = load_world("paper-office")
MODEL = Model(WORLD)
I = MODEL.index
R = WORLD.params.robot_diameter / 2.0
SOUTH = -math.pi / 2


def ctl(**kw) -> Controller:
    return Controller(MODEL, **kw)


def free(c: Controller, pose, **short) -> tuple[float, ...]:
    """The ranges the known walls give at pose, with rays `r<k>=value` replaced."""
    r = list(c.expected_ranges(pose))
    for k, v in short.items():
        r[int(k[1:])] = v
    return tuple(r)


def start_fd34(c: Controller, pose=(9.25, 8.25, SOUTH), t=0.0):
    c.set_operator(I["s4"], Action(FD, I["d3-4"]), pose, t)
    return pose


# ---- goal seeking and straight drives -------------------------------------------

def test_free_path_goal_seeking_drives_at_the_end_point():
    c = ctl()
    pose = start_fd34(c)
    assert c.path == ((9.25, 8.25), (9.2, 6.5))  # straight at the door centre: the plan's line
    cmd = c.step(0.0, pose, free(c, pose), I["s4"])
    assert cmd.state == "running" and c.last_vote.by == GOAL
    assert cmd.vel > 0.4
    bearing = math.atan2(6.5 - 8.25, 9.2 - 9.25)
    assert cmd.omega == pytest.approx(3.0 * (bearing - SOUTH), rel=1e-6)  # turns onto the line


def test_large_heading_error_turns_in_place_first():
    c = ctl()
    pose = start_fd34(c, (9.25, 8.25, 0.0))  # facing east, the door is south
    cmd = c.step(0.0, pose, free(c, pose), I["s4"])
    assert cmd.vel == 0.0 and cmd.omega == -2.0  # clockwise, at the limit


def test_turn_in_place_has_hysteresis():
    c = ctl()
    pose = start_fd34(c, (9.25, 8.25, SOUTH + 0.9))
    assert c.step(0.0, pose, free(c, pose), I["s4"]).vel == 0.0
    pose = (9.25, 8.25, SOUTH + 0.4)  # below the entry threshold, above the exit one
    assert c.step(0.05, pose, free(c, pose), I["s4"]).vel == 0.0
    pose = (9.25, 8.25, SOUTH)
    assert c.step(0.1, pose, free(c, pose), I["s4"]).vel > 0.0


def test_traverse_door_drives_beyond_the_hysteresis_ring():
    c = ctl()
    pose = (9.214, 6.95, SOUTH)
    c.set_operator(I["d3-4"], Action(TD, I["s3"]), pose, 0.0)
    goal = c.path[-1]
    d = MODEL.doors[I["d3-4"] - MODEL.n_sectors]
    assert math.hypot(goal[0] - d.cx, goal[1] - d.cy) > d.radius + MODEL.hysteresis
    assert goal[1] < d.cy and abs(goal[0] - d.cx) < 1e-9  # along the normal into S3
    cmd = c.step(0.0, pose, free(c, pose), I["d3-4"])
    assert cmd.vel > 0 and c.last_vote.by == DOOR  # near the door: the passage behaviour


def test_oblique_door_approach_is_aligned_clear_of_the_jambs():
    c = ctl()
    pose = (9.2, 5.9, math.pi)
    c.set_operator(I["s3"], Action(FD, I["d2-3"]), pose, 0.0)
    (a, w, g) = c.path
    assert g == (7.2, 6.5)
    for jamb in ((6.7, 6.5), (7.7, 6.5)):  # the gap's ends
        for p, q in ((a, w), (w, g)):
            assert _seg_dist(jamb, p, q) >= R + 0.05 - 1e-9


def test_goto_keeps_out_of_foreign_door_discs():
    c = ctl()
    pose = (5.1, 1.5, 0.0)
    c.set_operator(I["s6"], Action(GT, I["s5"]), pose, 0.0)
    pts = c.path
    assert len(pts) == 3 and pts[-1][0] > 10.5  # on across the portal into S5
    for p, q in zip(pts, pts[1:]):
        assert _seg_dist((9.5, 2.0), p, q) > 0.5  # D3,6's disc is not entered


def test_walls_have_door_gaps_and_open_links():
    walls = map_walls(WORLD)
    hits = [w for w in walls if w[0][1] == w[1][1] == 6.5 and w[0][0] < 9.2 < w[1][0]]
    assert hits == []  # the D3,4 gap
    assert not any(w[0][0] == w[1][0] == 5.0 and w[0][1] < 1.0 < w[1][1] for w in walls)


# ---- arbitration --------------------------------------------------------------------

def test_obstacle_straight_ahead_collision_stop_wins():
    c = ctl()
    pose = start_fd34(c)
    cmd = c.step(0.0, pose, free(c, pose, r0=0.03), I["s4"])
    assert c.last_vote.by == COLLISION_STOP
    assert cmd.vel <= 0.0 and cmd.state == "running"


def test_collision_stop_lets_the_robot_turn():
    c = ctl()
    pose = start_fd34(c, (9.25, 8.25, 0.0))
    cmd = c.step(0.0, pose, free(c, pose, r0=0.03), I["s4"])
    assert cmd.vel == 0.0 and cmd.omega < 0.0  # goal seeking's turn in place passes


def test_unknown_obstacle_ahead_is_avoided_toward_the_freer_side():
    c = ctl()
    pose = start_fd34(c)
    cmd = c.step(0.0, pose, free(c, pose, r1=0.2), I["s4"])  # front-left
    assert c.last_vote.by == AVOID and cmd.omega < 0.0 and 0.0 < cmd.vel < 0.5
    c = ctl()
    pose = start_fd34(c)
    cmd = c.step(0.0, pose, free(c, pose, r7=0.2), I["s4"])  # front-right
    assert c.last_vote.by == AVOID and cmd.omega > 0.0


def test_known_walls_do_not_trigger_avoidance():
    c = ctl()
    pose = (1.65, 4.0, SOUTH)  # in corridor S8, its east wall 0.075 m from the rim
    c.set_operator(I["s8"], Action(GT, I["s7"]), pose, 0.0)
    ranges = free(c, pose)
    assert ranges[2] < 0.1 and ranges[1] < 0.25
    cmd = c.step(0.0, pose, ranges, I["s8"])
    assert c.last_vote.by == GOAL and cmd.vel > 0.4


def test_obstacle_beside_the_way_is_ignored():
    c = ctl()
    pose = start_fd34(c)
    c.step(0.0, pose, free(c, pose, r2=0.2, r4=0.1), I["s4"])  # left and behind
    assert c.last_vote.by == GOAL


def test_profiles_fix_the_priorities():
    assert PROFILES[W].priorities == (STOP,)
    for op in (FD, TD, GT):
        pr = PROFILES[op].priorities
        assert pr[:2] == (STOP, COLLISION_STOP) and pr[-1] == GOAL
    assert PROFILES[TD].priorities.index(DOOR) < PROFILES[TD].priorities.index(AVOID)
    assert PROFILES[FD].priorities.index(AVOID) < PROFILES[FD].priorities.index(DOOR)
    assert DOOR not in PROFILES[GT].priorities
    assert PROFILES[FD].detect_closed and PROFILES[TD].detect_closed
    assert not PROFILES[GT].detect_closed


def _situation(**kw) -> Situation:
    base = dict(pose=(0.0, 0.0, 0.0), ranges=(4.0,) * 8, unexpected=(math.inf,) * 8,
                target=(1.0, 0.0), target_door=(1.0, 0.0), final=(3.0, 0.0), near_door=False,
                halt=False, escape=False, side=1, turning=False, max_speed=0.5,
                max_omega=2.0, max_alpha=3.0)
    base.update(kw)
    return Situation(**base)


def test_arbiter_takes_the_first_behaviour_with_an_opinion():
    p = PROFILES[FD]
    assert arbitrate(_situation(), p).by == GOAL
    assert arbitrate(_situation(near_door=True), p).by == DOOR
    assert arbitrate(_situation(escape=True, near_door=True), p).by == WALL_FOLLOW
    assert arbitrate(_situation(halt=True, escape=True), p) .by == STOP
    u = (0.2,) + (math.inf,) * 7
    assert arbitrate(_situation(unexpected=u, ranges=(0.2,) + (4.0,) * 7, escape=False), p).by == AVOID
    # TraverseDoor: the door passage outranks avoidance
    assert arbitrate(_situation(unexpected=u, ranges=(0.2,) + (4.0,) * 7, near_door=True),
                     PROFILES[TD]).by == DOOR
    assert arbitrate(_situation(), p, only=(STOP,)).by == STOP  # nothing enabled: stand still


# ---- operator states --------------------------------------------------------------

def test_wait_commands_zero_and_is_idle():
    c = ctl()
    pose = (9.25, 8.25, 0.3)
    c.set_operator(I["s4"], WAIT, pose, 0.0)
    for k in range(3):
        assert c.step(0.05 * k, pose, free(c, pose, r0=0.01), I["s4"]) == Command(0.0, 0.0, "idle")
    assert c.step(100.0, pose, free(c, pose), I["s4"]).state == "idle"  # never done, no timeout


def test_no_operator_is_idle():
    c = ctl()
    assert c.step(0.0, (1.0, 1.0, 0.0), (4.0,) * 8, I["s7"]) == Command(0.0, 0.0, "idle")


def test_done_on_the_target_vertex_then_stop_until_a_new_operator():
    c = ctl()
    pose = start_fd34(c)
    assert c.step(0.0, pose, free(c, pose), I["s4"]).state == "running"
    p2 = (9.214, 6.99, SOUTH)
    assert c.step(0.05, p2, free(c, p2), I["d3-4"]) == Command(0.0, 0.0, "done")
    assert c.step(0.10, p2, free(c, p2), I["d3-4"]) == Command(0.0, 0.0, "done")
    c.set_operator(I["d3-4"], Action(TD, I["s3"]), p2, 0.15)
    assert c.step(0.15, p2, free(c, p2), I["d3-4"]).state == "running"


def test_no_progress_fails_with_timeout():
    c = ctl(progress_timeout=8.0)
    pose = start_fd34(c)
    t = 0.0
    while t < 7.95:
        assert c.step(t, pose, free(c, pose), I["s4"]).state == "running"
        t = round(t + 0.05, 9)
    t = 8.05
    cmd = c.step(t, pose, free(c, pose), I["s4"])
    assert (cmd.state, cmd.reason, cmd.vel, cmd.omega) == ("failed", "timeout", 0.0, 0.0)
    assert c.step(t + 1, pose, free(c, pose), I["s4"]).state == "failed"


def test_progress_resets_the_timeout():
    c = ctl(progress_timeout=8.0)
    pose = start_fd34(c)
    y = 8.25
    for k in range(300):  # 15 s, creeping 0.06 m every 5 s
        t = 0.05 * k
        if k and k % 100 == 0:
            y -= 0.06
        p = (9.25, y, SOUTH)
        assert c.step(t, p, free(c, p), I["s4"]).state == "running"


def test_same_action_while_running_carries_on():
    c = ctl(progress_timeout=8.0)
    pose = start_fd34(c)
    path = c.path
    for k in range(100):
        c.step(0.05 * k, pose, free(c, pose), I["s4"])
    start_fd34(c, (9.0, 8.0, 0.0), t=5.0)  # same action: ignored, timer keeps running
    assert c.path == path
    assert c.step(8.1, pose, free(c, pose), I["s4"]).reason == "timeout"


def test_same_action_after_failure_starts_afresh():
    c = ctl(progress_timeout=1.0)
    pose = start_fd34(c)
    c.step(0.0, pose, free(c, pose), I["s4"])
    assert c.step(1.1, pose, free(c, pose), I["s4"]).state == "failed"
    start_fd34(c, pose, t=2.0)
    assert c.step(2.0, pose, free(c, pose), I["s4"]).state == "running"


def _closed_scan(c: Controller, pose):
    """Ranges at pose with D3,6's gap (y = 2) blocked."""
    r = list(c.expected_ranges(pose))
    x, y, th = pose
    for k in range(8):
        a = th + k * math.pi / 4
        if math.sin(a) < -1e-9:
            t = (y - 2.0) / -math.sin(a)
            hx = x + t * math.cos(a)
            if 9.0 <= hx <= 10.0 and t - R < r[k]:
                r[k] = t - R
    return tuple(r)


def test_closed_door_in_the_way_fails_naming_it():
    c = ctl()
    pose = (9.5, 3.0, SOUTH)
    c.set_operator(I["s3"], Action(FD, I["d3-6"]), pose, 0.0)
    states = [c.step(0.05 * k, pose, _closed_scan(c, pose), I["s3"]) for k in range(3)]
    assert states[0].state == "running"  # confirmed on the second tick
    assert (states[1].state, states[1].reason, states[1].door) == ("failed", "door closed", "d3-6")


def test_closed_door_seen_from_inside_the_disc_fails_traverse():
    c = ctl()
    pose = (9.5, 2.4, SOUTH)
    c.set_operator(I["d3-6"], Action(TD, I["s6"]), pose, 0.0)
    c.step(0.0, pose, _closed_scan(c, pose), I["d3-6"])
    cmd = c.step(0.05, pose, _closed_scan(c, pose), I["d3-6"])
    assert (cmd.state, cmd.reason, cmd.door) == ("failed", "door closed", "d3-6")


def test_open_door_and_far_door_are_not_closed():
    c = ctl()
    pose = (9.5, 3.0, SOUTH)
    c.set_operator(I["s3"], Action(FD, I["d3-6"]), pose, 0.0)
    for k in range(5):
        assert c.step(0.05 * k, pose, free(c, pose), I["s3"]).state == "running"
    c = ctl()
    far = (9.5, 4.0, SOUTH)  # 2 m away: not judged yet
    c.set_operator(I["s3"], Action(FD, I["d3-6"]), far, 0.0)
    for k in range(5):
        assert c.step(0.05 * k, far, _closed_scan(c, far), I["s3"]).state == "running"


def test_goto_does_not_fail_on_a_closed_door_beside_it():
    c = ctl()
    pose = (9.5, 1.4, 0.0)
    c.set_operator(I["s6"], Action(GT, I["s5"]), pose, 0.0)
    for k in range(3):
        assert c.step(0.05 * k, pose, _closed_scan(c, pose), I["s6"]).state == "running"


# ---- wall following -------------------------------------------------------------------

def test_wall_following_engages_after_no_progress_with_an_obstacle_ahead():
    c = ctl()
    pose = start_fd34(c)
    blocked = free(c, pose, r0=0.3, r1=0.35, r7=0.35)
    by = []
    for k in range(60):
        c.step(0.05 * k, pose, blocked, I["s4"])
        by.append(c.last_vote.by)
    assert by[0] == AVOID and by[-1] == WALL_FOLLOW
    assert by.index(WALL_FOLLOW) * 0.05 == pytest.approx(2.55, abs=0.06)


# ---- contracts ---------------------------------------------------------------------------

def test_same_inputs_give_the_same_commands():
    def run():
        c = ctl()
        out = []
        pose = start_fd34(c, (9.25, 8.25, 0.4))
        for k in range(40):
            p = (9.25 - 0.001 * k, 8.25 - 0.01 * k, 0.4 - 0.05 * k)
            out.append(c.step(0.05 * k, p, free(c, p, r1=0.3 + 0.01 * k), I["s4"]))
        return out
    assert run() == run()


def test_centre_ranges_give_the_same_commands_as_rim_ranges():
    rim, cen = ctl(), ctl(range_origin="centre")
    pose = start_fd34(rim)
    start_fd34(cen)
    r = free(rim, pose, r1=0.2)
    assert rim.step(0.0, pose, r, I["s4"]) == cen.step(0.0, pose, tuple(x + R for x in r), I["s4"])


def test_commands_respect_the_limits():
    c = ctl(max_speed=0.3, max_omega=1.0)
    pose = start_fd34(c, (9.25, 8.25, math.pi))
    for k in range(40):
        p = (9.25, 8.25 - 0.02 * k, math.pi - 0.1 * k)
        cmd = c.step(0.05 * k, p, free(c, p), I["s4"])
        assert -0.03 - 1e-12 <= cmd.vel <= 0.3 and -1.0 <= cmd.omega <= 1.0


def test_bad_inputs_are_rejected():
    c = ctl()
    with pytest.raises(ValueError):
        c.set_operator(I["s4"], Action(TD, I["s3"]), (9.25, 8.25, 0.0), 0.0)  # not in S4
    start_fd34(c)
    with pytest.raises(ValueError):
        c.step(0.0, (9.25, 8.25, 0.0), (1.0,) * 7, I["s4"])
    with pytest.raises(ValueError):
        Controller(MODEL, range_origin="nose")


def _seg_dist(p, a, b) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / L2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)
