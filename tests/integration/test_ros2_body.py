"""The agent's ROS 2 body against a ROS robot made of shared.wire.ros2 on a router.

In one process: a router session standing for the robot's rmw_zenohd, with a robot that
publishes a 360-ray LaserScan and an amcl-style PoseWithCovarianceStamped in the map
frame; the body (its own client session) and the team's session beside it.
"""

from __future__ import annotations

import math
import time

import pytest

pytest.importorskip("rosbags")

from agent.ros2body import Ros2Body, clamp, fold_rays  # noqa: E402
from agent.node import AgentConfig  # noqa: E402
from shared.core.model import Model  # noqa: E402
from shared.core.worldfile import load_world  # noqa: E402
from shared.wire import ros2  # noqa: E402
from shared.wire.ros2 import RosBodyConfig, to_world  # noqa: E402
from shared.wire.messages import DropCounter  # noqa: E402
from shared.wire.supervise import free_ports  # noqa: E402
from shared.wire.transport import Inbox, ZenohArgs, open_session  # noqa: E402

SHIFT = (1.0, 2.0, 0.0)  # map -> world


def _wait(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not pred():
        time.sleep(0.02)
    return pred()


@pytest.fixture
def rig():
    world = load_world("paper-office")
    port, = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    with open_session(ZenohArgs(mode="router", listen=(ep,))) as router, \
            open_session(ZenohArgs(team="t")) as team:
        robot = ros2.Node(router, 0, "/robot1", "turtlebot")
        twists = []
        robot.subscribe("cmd_vel", ros2.TWIST, twists.append)
        rc = RosBodyConfig(namespace="/robot1", connect=(ep,), pose_type="pose",
                           pose_topic="amcl_pose", map_to_world=SHIFT, max_linear=0.3,
                           max_angular=1.0, range_offset=0.1, ray_window=math.radians(5))
        cfg = AgentConfig(robot=1, zenoh=ZenohArgs(team="t"), body="ros2", ros=rc)
        drops = DropCounter()
        body = Ros2Body(cfg, Model(world), team, drops)
        inbox = Inbox()
        body.declare(inbox)
        time.sleep(0.3)  # the subscriptions reach the router
        yield dict(world=world, router=router, team=team, robot=robot, twists=twists,
                   body=body, inbox=inbox, drops=drops)
        robot.close()


def _pump(rig, n: int, timeout: float = 5.0) -> list:
    """Take `n` samples from the inbox into the body; the scans they completed."""
    out, taken, end = [], 0, time.monotonic() + timeout
    while taken < n and time.monotonic() < end:
        rig["inbox"].wait(0.05)
        for kind, sample in rig["inbox"].drain():
            taken += 1
            s = rig["body"].take(kind, sample)
            if s is not None:
                out.append(s)
    assert taken == n
    return out


def test_scans_poses_and_commands_cross_the_ros_wire_and_garbage_is_counted(rig):
    body, robot, router = rig["body"], rig["robot"], rig["router"]
    start = rig["world"].robots[0].position
    pose_pub = robot.publisher("amcl_pose", ros2.POSE_COV)
    scan_pub = robot.publisher("scan", ros2.LASER_SCAN)
    scan_key = scan_pub.key
    router.put(scan_key, b"\x00\x01\x00\x00garbage", attachment=ros2.pack_attachment(1, 0, bytes(16)))
    router.put(scan_key, ros2.encode(ros2.laser_scan(0.0, "laser", [1.0] * 8, 4.0), ros2.LASER_SCAN))
    pose_pub.put(ros2.pose_cov(1.0, "map", start[0] - SHIFT[0], start[1] - SHIFT[1], 0.5))
    assert _pump(rig, 3) == []  # nothing to act on before a good scan
    rays = [3.0] * 360
    rays[90] = 0.8  # 90 deg: ranger 2 sees it
    rays[3] = float("inf")  # near the heading, but invalid: ranger 0 keeps its other rays
    scan_pub.put(ros2.laser_scan(1.0, "laser", rays, 3.5, increment=math.radians(1)))
    got = _pump(rig, 1)
    assert rig["drops"].snapshot().get("ros:ros-scan") == 2  # bad CDR; no attachment
    assert len(got) == 1
    s = got[0]
    assert (s.x, s.y) == pytest.approx(start) and s.theta == pytest.approx(0.5)
    assert s.vertex == rig["world"].robots[0].sector
    assert s.ranges[2] == pytest.approx(0.7) and s.ranges[0] == pytest.approx(2.9)
    body.command(s.tick, 5.0, -9.0, 0, 0)
    assert _wait(lambda: len(rig["twists"]) == 1)
    msg, seq, gid = ros2.Node.take(rig["twists"][0], ros2.TWIST)
    assert (msg.linear.x, msg.angular.z) == (0.3, -1.0) and seq == 1 and len(gid) == 16
    body.team(False)  # the coordinator is gone: stop, and stay stopped
    body.command(s.tick + 1, 0.2, 0.1, 0, 0)
    body.close()  # the agent exits: a last zero Twist
    assert _wait(lambda: len(rig["twists"]) == 4)
    rest = [ros2.Node.take(t, ros2.TWIST) for t in rig["twists"][1:]]
    assert [(m.linear.x, m.angular.z) for m, _, _ in rest] == [(0.0, 0.0)] * 3
    assert [q for _, q, _ in rest] == [2, 3, 4]


def test_the_body_is_a_client_of_the_robots_router_beside_the_team_session(rig):
    body, router, team = rig["body"], rig["router"], rig["team"]
    assert _wait(lambda: list(body.s.info.routers_zid()) == [router.zid()])
    assert list(body.s.info.peers_zid()) == []
    assert body.s.zid() != team.zid()
    toks = [str(r.ok.key_expr) for r in router.liveliness().get(f"{ros2.ADMIN}/0/**", timeout=1)
            if r.ok]
    mine = [ros2.parse_token(k) for k in toks if str(body.s.zid()) in k]
    assert {(t["kind"], t.get("topic")) for t in mine} == {
        ("NN", None), ("MP", "/robot1/cmd_vel"), ("MS", "/robot1/scan"),
        ("MS", "/robot1/amcl_pose")}
    assert {t["namespace"] for t in mine} == {"/robot1"}


def test_rays_fold_onto_eight_rangers():
    eight = [float(k) for k in range(8)]
    assert fold_rays(eight, 0.0, math.pi / 4, 0.0, 10.0, 4.0) == (0, 1, 2, 3, 4, 4, 4, 4)
    # a scan from -pi to pi (TurtleBot-style): ranger 4 (180 deg) wraps to the first ray
    rays = [2.0] * 720
    rays[0] = 0.5
    out = fold_rays(rays, -math.pi, math.pi / 360, 0.1, 3.5, 4.0)
    assert out[4] == 0.5 and set(out[:4] + out[5:]) == {2.0}
    nan = fold_rays([float("nan"), 0.05, 9.0], 0.0, math.pi / 4, 0.1, 3.5, 4.0)
    assert nan == (4.0,) * 8  # NaN, under range_min, over range_max: nothing seen
    assert fold_rays([], 0.0, 0.1, 0.0, 1.0, 4.0) == (4.0,) * 8


def test_map_to_world_and_clamps():
    assert to_world(1.0, 0.0, 0.0, (0.0, 0.0, math.pi / 2)) == pytest.approx((0.0, 1.0, math.pi / 2))
    assert to_world(1.0, 2.0, 0.3, (0.5, -1.0, 0.0)) == (1.5, 1.0, 0.3)
    assert clamp(1.0, -5.0, 0.5, 2.0) == (0.5, -2.0)
    assert clamp(float("nan"), 0.1, 0.5, 2.0) == (0.0, 0.0)


def test_a_config_file_is_read_and_checked(tmp_path):
    p = tmp_path / "tb.json"
    p.write_text('{"pose_topic": "amcl_pose", "pose_type": "pose", "map_to_world": [1, 2, 0]}')
    c = RosBodyConfig.load(str(p), namespace="/robot2")
    assert (c.pose_topic, c.namespace, c.map_to_world, c.cmd_topic) == \
        ("amcl_pose", "/robot2", (1, 2, 0), "cmd_vel")
    p.write_text('{"pose_topik": "x"}')
    with pytest.raises(ValueError, match="pose_topik"):
        RosBodyConfig.load(str(p))


def test_on_the_sim_clock_only_the_pose_wakes_the_agent(rig):
    """Against worldsim --ros2 a tick is Clock, LaserScan, Odometry on one subscriber:
    the first two are filed without a wake, the Odometry (it completes the scan) rings."""
    world, router = rig["world"], rig["router"]
    rc = RosBodyConfig(namespace="/robot2", connect=rig["body"].rc.connect, sim_clock=True)
    cfg = AgentConfig(robot=2, zenoh=ZenohArgs(team="t"), body="ros2", ros=rc)
    body, inbox = Ros2Body(cfg, Model(world), rig["team"], DropCounter()), Inbox()
    body.declare(inbox)
    sim = ros2.Node(router, 0, "/robot2", "worldsim")
    scan_pub = sim.publisher("scan", ros2.LASER_SCAN)
    odom_pub = sim.publisher("odom", ros2.ODOMETRY)
    time.sleep(0.3)  # the subscription reaches the router
    try:
        router.put(ros2.sim_key(0, "/robot2", "clock"), b"any")
        scan_pub.put(ros2.laser_scan(1.0, "laser", [1.0] * 8, 4.0))
        assert _wait(lambda: len(list(inbox._q)) == 2)
        assert not inbox._bell.is_set()
        p = world.robots[1].position
        odom_pub.put(ros2.odometry(1.0, "map", "base", p[0], p[1], 0.0))
        assert _wait(inbox._bell.is_set)
        assert [str(s.key_expr).rsplit("/", 3)[1] for _, s in inbox.drain()][1:] == ["scan", "odom"]
    finally:
        sim.close()
        body.close()
