"""worldsim.physics and worldsim.engine: geometry, drive, doors, furniture, determinism."""

from __future__ import annotations

import math

import pytest

from shared.wire.messages import Cmd
from shared.core.worldfile import bundled_worlds, load_world
from worldsim.engine import Engine, EngineConfig
from worldsim.physics import Limits, PhysicsWorld, _seg_rect_dist, draw_doors


@pytest.fixture(scope="module")
def office():
    return load_world("paper-office")


def run(pw: PhysicsWorld, seconds: float) -> None:
    for _ in range(round(seconds / pw.dt)):
        pw.step()


def test_seed_0_closes_d3_6_and_opens_every_certain_door(office):
    doors = draw_doors(office, 0)
    assert doors["d3-6"] is False
    assert all(doors[d.id] for d in office.doors if d.open_probability >= 1.0)
    pw = PhysicsWorld(office, seed=0)
    assert pw.door_open("d3-6") is False
    assert PhysicsWorld(office, seed=0, doors={"d3-6": True}).door_open("d3-6") is True


def test_door_draw_follows_the_open_probability(office):
    opened = sum(draw_doors(office, s)["d3-6"] for s in range(400))
    assert 50 <= opened <= 110  # o = 0.2


def test_ranges_match_the_geometry_from_the_rim(office):
    pw = PhysicsWorld(office)
    pw.add_robot(3, 4.0, 8.25, 0.0)  # S2, a hall 0..8 x 6.5..10 with doors at y = 6.5
    r = pw.radius
    diag = 1.75 * math.sqrt(2) - r
    expect = [4.0 - r, diag, 1.75 - r, diag, 4.0 - r, diag, 4.0, 2.0 * math.sqrt(2) - r]
    # index 6 looks south through the open door D1,2a; index 7 through D1,2b to S1's east wall
    assert pw.ranges(3) == pytest.approx(expect, abs=1e-6)


def test_ranges_turn_with_the_heading(office):
    pw = PhysicsWorld(office)
    pw.add_robot(3, 4.0, 8.25, math.pi / 2)
    r = pw.radius
    got = pw.ranges(3)
    assert got[0] == pytest.approx(1.75 - r, abs=1e-6)  # north
    assert got[2] == pytest.approx(4.0 - r, abs=1e-6)  # west
    assert got[6] == pytest.approx(4.0 - r, abs=1e-6)  # east


def test_ranges_see_other_robots_not_themselves(office):
    pw = PhysicsWorld(office)
    pw.add_robot(1, 3.0, 8.25, 0.0)
    pw.add_robot(2, 4.5, 8.25, 0.0)
    assert pw.ranges(1)[0] == pytest.approx(1.5 - 2 * pw.radius, abs=1e-6)
    assert pw.ranges(2)[4] == pytest.approx(1.5 - 2 * pw.radius, abs=1e-6)


def test_noise_is_seeded(office):
    a, b = (PhysicsWorld(office, seed=5, noise=0.02) for _ in range(2))
    for pw in (a, b):
        pw.add_robot(3, 4.0, 8.25)
    ra, rb = a.ranges(3), b.ranges(3)
    assert ra == rb
    clean = PhysicsWorld(office, seed=5)
    clean.add_robot(3, 4.0, 8.25)
    assert max(abs(x - y) for x, y in zip(ra, clean.ranges(3))) < 0.1


def test_robot_driven_forward_stops_at_the_wall(office):
    pw = PhysicsWorld(office)
    pw.add_robot(3, 4.0, 8.25, 0.0)
    pw.command(3, 1.0, 0.0)
    run(pw, 10.0)
    x, y, th = pw.pose(3)
    assert x == pytest.approx(8.0 - pw.radius, abs=0.01)
    assert y == pytest.approx(8.25, abs=1e-6) and th == pytest.approx(0.0, abs=1e-6)
    assert pw.ranges(3)[0] < 0.01
    assert abs(pw.velocity(3)[0]) < 1e-3


def test_commands_are_clamped_and_ramped(office):
    lim = Limits(max_vel=0.5, max_omega=1.0, max_acc=1.0, max_alpha=2.0)
    pw = PhysicsWorld(office, limits=lim)
    pw.add_robot(3, 4.0, 8.25, 0.0)
    pw.command(3, 9.0, -9.0)
    pw.step()
    assert pw.commanded(3) == pytest.approx((0.01, -0.02))
    run(pw, 1.0)
    assert pw.commanded(3) == pytest.approx((0.5, -1.0))
    assert pw.velocity(3)[0] == pytest.approx(0.5, abs=0.01)
    assert pw.velocity(3)[1] == pytest.approx(-1.0, abs=0.01)


def _drive_south(pw: PhysicsWorld, rid: int, seconds: float) -> None:
    pw.command(rid, 0.5, 0.0)
    run(pw, seconds)


def test_open_door_lets_a_robot_through_closed_one_blocks(office):
    open_ = PhysicsWorld(office)
    closed = PhysicsWorld(office, doors={"d1-2a": False})
    for pw in (open_, closed):
        pw.add_robot(3, 4.0, 7.5, -math.pi / 2)
        _drive_south(pw, 3, 5.0)
    assert open_.pose(3)[1] < 6.0
    assert closed.pose(3)[1] == pytest.approx(6.5 + closed.radius, abs=0.01)


def test_doors_change_at_run_time(office):
    pw = PhysicsWorld(office)
    assert pw.set_door("d1-2a", False) is True
    assert pw.set_door("d1-2a", False) is False
    pw.add_robot(3, 4.0, 7.5, -math.pi / 2)
    _drive_south(pw, 3, 3.0)
    assert pw.pose(3)[1] > 6.5
    pw.set_door("d1-2a", True)
    _drive_south(pw, 3, 3.0)
    assert pw.pose(3)[1] < 6.0
    with pytest.raises(KeyError):
        pw.set_door("nope", True)


def test_robots_collide_and_a_stopped_robot_holds(office):
    pw = PhysicsWorld(office)
    pw.add_robot(1, 3.0, 8.25, 0.0)
    pw.add_robot(2, 5.0, 8.25, 0.0)
    pw.command(1, 0.6, 0.0)
    run(pw, 6.0)
    (x1, _, _), (x2, _, _) = pw.pose(1), pw.pose(2)
    assert x2 - x1 >= 2 * pw.radius - 0.01
    assert x2 == pytest.approx(5.0, abs=0.05)


def test_walls_leave_links_open_and_doors_as_gaps(office):
    pw = PhysicsWorld(office)
    # corridor S7 -> S6 across the link x = 5: nothing in the way
    pw.add_robot(1, 4.0, 1.0, 0.0)
    assert pw.ranges(1)[0] == pytest.approx(4.0)
    pw.command(1, 0.6, 0.0)
    run(pw, 4.0)
    assert pw.pose(1)[0] > 5.5


def test_furniture_grows_with_clutter_and_keeps_drives_clear(office):
    pw = PhysicsWorld(office, seed=0)
    by = {s.id: [b for b in pw.boxes if b.sector == s.id] for s in office.sectors}
    for s in office.sectors:
        if s.clutter == 0:
            assert not by[s.id]
    assert len(by["s1"]) > len(by["s3"]) >= 1  # c = 0.7 vs 0.1
    clear = office.params.robot_diameter + 0.1
    for s in office.sectors:
        segs, discs = pw._keep_clear(s)
        for b in by[s.id]:
            rect = b[1:]
            assert s.xmin - 1e-9 <= rect[0] and rect[2] <= s.xmax + 1e-9
            assert s.ymin - 1e-9 <= rect[1] and rect[3] <= s.ymax + 1e-9
            touches = (abs(rect[0] - s.xmin) < 1e-9 or abs(rect[2] - s.xmax) < 1e-9
                       or abs(rect[1] - s.ymin) < 1e-9 or abs(rect[3] - s.ymax) < 1e-9)
            assert touches, "furniture stands against a wall"
            assert all(_seg_rect_dist(p, q, rect) >= clear - 1e-9 for p, q in segs)
    assert [tuple(b) for b in PhysicsWorld(office, seed=0).boxes] == [tuple(b) for b in pw.boxes]
    assert [tuple(b) for b in PhysicsWorld(office, seed=1).boxes] != [tuple(b) for b in pw.boxes]


def test_same_script_gives_identical_trajectories(office):
    def trace():
        pw = PhysicsWorld(office, seed=3)
        pw.add_robot(1, 9.25, 8.25)
        pw.add_robot(3, 4.0, 8.25)
        out = []
        for k in range(400):
            if k % 5 == 0:
                pw.command(1, 0.4, math.sin(k / 30.0))
                pw.command(3, 0.6, -0.5 * math.cos(k / 20.0))
            pw.step()
            out.append(pw.pose(1) + pw.pose(3) + pw.ranges(3))
        return out

    assert trace() == trace()


# ---- engine -----------------------------------------------------------------

def cmd(robot: int, tick: int, vel=0.5, omega=0.0, sender=None, epoch=0, stage=0) -> Cmd:
    return Cmd(sender=sender or str(robot), robot=robot, tick=tick, vel=vel, omega=omega,
               epoch=epoch, stage=stage)


def test_engine_places_the_worlds_robots_and_localises_them(office):
    e = Engine(office, EngineConfig())
    assert e.robot_ids == (1, 2, 3)
    assert [e.vertex_id(r) for r in e.robot_ids] == ["s4", "s9", "s2"]
    assert Engine(office, EngineConfig(robots=1)).robot_ids == (1,)
    big = Engine(office, EngineConfig(robots=6))
    assert big.robot_ids == (1, 2, 3, 4, 5, 6)
    pts = [big.physics.pose(r)[:2] for r in big.robot_ids]
    d = office.params.robot_diameter
    assert all(math.dist(a, b) >= d for i, a in enumerate(pts) for b in pts[i + 1:])


def test_engine_accepts_current_cmds_and_rejects_the_rest(office):
    e = Engine(office, EngineConfig())
    assert e.accept(3, cmd(3, 0, epoch=1, stage=2)) is None
    assert e.answered == {3}
    assert e.accept(2, cmd(3, 0)) == "cmd:wrong-robot"
    assert e.accept(None, cmd(3, 0)) == "cmd:wrong-robot"
    assert e.accept(9, cmd(9, 0)) == "cmd:unknown-robot"
    assert e.accept(3, cmd(3, 1)) == "cmd:future"
    assert e.waiting_for({1, 3, 42}) == {1}
    e.advance()
    assert e.accept(3, cmd(3, 0)) == "cmd:stale"
    assert e.scan_msg(3).epoch == 1 and e.scan_msg(3).stage == 2
    assert e.scan_msg(3).tick == 1 and e.pose_msg(3).t == pytest.approx(0.05)


def test_engine_brakes_a_robot_whose_commands_stop(office):
    e = Engine(office, EngineConfig(cmd_timeout=0.5))
    for _ in range(10):
        e.accept(3, cmd(3, e.tick, vel=0.6))
        e.advance()
    assert e.physics.velocity(3)[0] > 0.4
    for _ in range(30):  # 0.5 s timeout, then at most 0.6 s of braking
        e.advance()
    assert abs(e.physics.velocity(3)[0]) < 1e-6
    assert e.state()["robots"][2]["braking"] is True
    x = e.physics.pose(3)[0]
    e.advance()
    assert e.physics.pose(3)[0] == pytest.approx(x, abs=1e-9)


@pytest.mark.parametrize("name", bundled_worlds())
def test_every_bundled_world_builds_with_free_starts_and_clear_drives(name):
    world = load_world(name)
    e = Engine(world, EngineConfig(seed=7))
    assert e.robot_ids == tuple(r.id for r in world.robots)
    assert all(e.vertex_id(r) == rs.sector for r, rs in zip(e.robot_ids, world.robots))
    clear = world.params.robot_diameter + 0.1
    for s in world.sectors:
        segs, _ = e.physics._keep_clear(s)
        for b in (b for b in e.physics.boxes if b.sector == s.id):
            assert all(_seg_rect_dist(p, q, b[1:]) >= clear - 1e-9 for p, q in segs)
    again = Engine(world, EngineConfig(seed=7))
    for eng in (e, again):
        for k in range(40):
            for r in eng.robot_ids:
                eng.accept(r, cmd(r, eng.tick, vel=0.5, omega=math.sin(k / 5 + r)))
            eng.advance()
    assert [e.physics.pose(r) for r in e.robot_ids] == [again.physics.pose(r) for r in e.robot_ids]


def test_touching_names_walls_robots_and_furniture(office):
    pw = PhysicsWorld(office)
    pw.add_robot(1, 3.0, 8.25, 0.0)
    pw.add_robot(2, 5.0, 8.25, 0.0)
    assert pw.touching(1) == pw.touching(2) == frozenset()
    pw.command(1, 0.6, 0.0)
    run(pw, 6.0)
    assert pw.touching(1) == pw.touching(2) == {"robot"}  # 1 pushes against 2
    pw.command(2, 0.6, 0.0)
    run(pw, 10.0)  # 2 drives on to the hall's east wall, 1 follows
    assert "wall" in pw.touching(2)
    box = next(b for b in pw.boxes if b.sector == "s1")
    cx, cy = (box.xmin + box.xmax) / 2, (box.ymin + box.ymax) / 2
    pw.add_robot(3, cx, box.ymax + pw.radius + 0.3, -math.pi / 2)  # north of it, facing south
    pw.command(3, 0.5, 0.0)
    run(pw, 3.0)
    assert "furniture" in pw.touching(3)
