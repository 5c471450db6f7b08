"""The pose bridge's core (worldsim.posebridge): ROS poses in, the team's Poses and world
state out, with no Zenoh; its config file; and what it does not import."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import msgpack
import pytest

pytest.importorskip("rosbags")

from shared.core.worldfile import load_world  # noqa: E402
from shared.wire import ros2  # noqa: E402
from shared.wire.messages import DropCounter  # noqa: E402
from shared.wire.ros2 import RosBodyConfig  # noqa: E402
from worldsim.posebridge import PoseBridge, load_robots  # noqa: E402
from tests.imports import modules_after  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TF = (3.0, -1.0, math.pi / 2)  # map -> world: rotate a quarter turn, then shift


class _Bytes:
    def __init__(self, b: bytes):
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class _Sample:
    """What the bridge reads of a zenoh sample: its payload and attachment."""

    def __init__(self, payload: bytes, attachment: bytes | None = ros2.pack_attachment(1, 0, bytes(16))):
        self.payload = _Bytes(payload)
        self.attachment = None if attachment is None else _Bytes(attachment)


def _to_map(x: float, y: float, theta: float):
    """The map-frame pose that TF carries to world (x, y, theta)."""
    dx, dy, dth = TF
    c, s = math.cos(-dth), math.sin(-dth)
    return c * (x - dx) - s * (y - dy), s * (x - dx) + c * (y - dy), theta - dth


def _odom(t: float, x: float, y: float, theta: float, vel: float = 0.0) -> _Sample:
    mx, my, mth = _to_map(x, y, theta)
    return _Sample(ros2.encode(ros2.odometry(t, "map", "base_link", mx, my, mth, vel, 0.1),
                               ros2.ODOMETRY))


@pytest.fixture
def bridge():
    world = load_world("paper-office")
    rc = RosBodyConfig(namespace="/robot1", map_to_world=TF)
    amcl = RosBodyConfig(namespace="/robot2", pose_topic="amcl_pose", pose_type="pose")
    return PoseBridge(world, ((1, rc), (2, amcl)), DropCounter())


def test_a_map_pose_is_carried_into_the_world_localised_and_stamped_with_its_tick(bridge):
    p = bridge.take(1, _odom(12.345, 9.25, 8.25, 0.3, vel=0.2))  # robot 1's start, in s4
    assert (p.sender, p.robot, p.vertex, p.tick) == ("worldsim", 1, "s4", 246)
    assert (p.x, p.y, p.theta, p.t) == pytest.approx((9.25, 8.25, 0.3, 12.345))
    assert (p.vel, p.omega) == pytest.approx((0.2, 0.1))
    door = bridge.world.door("d1-2a")  # (4.0, 6.5), radius 0.5, between s1 and s2
    assert bridge.take(1, _odom(12.40, door.cx, door.cy - 0.45, 0.0)).vertex == "d1-2a"
    # left only beyond radius + hysteresis: still in the door 0.55 m from its centre
    assert bridge.take(1, _odom(12.45, door.cx, door.cy - 0.55, 0.0)).vertex == "d1-2a"
    assert bridge.take(1, _odom(12.50, door.cx, door.cy - 0.75, 0.0)).vertex == "s1"
    cov = ros2.pose_cov(13.0, "map", 4.0, 8.25, 1.0)  # robot 2: amcl-style, no map_to_world
    p2 = bridge.take(2, _Sample(ros2.encode(cov, ros2.POSE_COV)))
    assert (p2.robot, p2.vertex, p2.tick, p2.vel) == (2, "s2", 260, 0.0)
    assert bridge.entered == {"s4", "s1", "s2"}  # sectors only, never a door
    assert bridge.drops.snapshot() == {}


def test_malformed_ros_samples_and_poses_off_the_map_are_dropped_and_counted(bridge):
    good = _odom(1.0, 9.25, 8.25, 0.0)
    nan = _Sample(ros2.encode(ros2.odometry(1.0, "map", "b", float("nan"), 0.0, 0.0),
                              ros2.ODOMETRY))
    early = ros2.odometry(1.0, "map", "b", 0.0, 0.0, 0.0)
    early.header.stamp.sec = -5  # stamped before 1970: no tick
    for bad in (_Sample(b"\x00\x01\x00\x00garbage"), _Sample(good.payload.b, None),
                _Sample(good.payload.b, b"short"), nan,
                _Sample(ros2.encode(early, ros2.ODOMETRY)),
                _Sample(ros2.encode(ros2.pose_cov(1.0, "map", 0.0, 0.0, 0.0), ros2.POSE_COV))):
        assert bridge.take(1, bad) is None
    assert bridge.take(1, _odom(1.0, -50.0, 8.25, 0.0)) is None  # outside every sector
    assert bridge.drops.snapshot() == {"ros:pose:1": 6, "off-map:1": 1}
    assert bridge.state()["robots"] == [] and bridge.entered == set()
    assert bridge.take(1, good).vertex == "s4"  # and the next good one is taken


def test_the_world_state_is_what_a_restarted_coordinator_recovers_from(bridge, tmp_path):
    import threading

    from coordinator.node import Coordinator, CoordinatorConfig
    from shared.wire.transport import ZenohArgs

    bridge.take(1, _odom(2.0, 9.25, 8.25, 0.0))
    bridge.take(1, _odom(2.5, 9.75, 8.0, 0.0))  # still s4
    bridge.take(2, _Sample(ros2.encode(ros2.pose_cov(2.2, "map", 4.0, 8.25, 0.0),
                                       ros2.POSE_COV)))
    st = msgpack.unpackb(msgpack.packb(bridge.state(), use_bin_type=True), raw=False)
    assert (st["epoch"], st["stage"], st["tick"], st["entered"]) == (0, 0, 50, ["s2", "s4"])
    assert [(r["id"], r["vertex"], r["tick"]) for r in st["robots"]] == [(1, "s4", 50), (2, "s2", 44)]
    c = Coordinator(CoordinatorConfig(bridge.world, ZenohArgs(team="t"), tmp_path / "stages.log",
                                      tmp_path / "summary.json"), threading.Event())
    c.log.close()

    class Reply:
        ok = _Sample(msgpack.packb(bridge.state(), use_bin_type=True))

    c._on_world_reply(Reply(), 0.0)
    assert c._entered == {"s2", "s4"} and c.state.epoch == 1 and not c.drops.snapshot()


def _config(tmp_path, d) -> str:
    p = tmp_path / "bridge.json"
    p.write_text(d if isinstance(d, str) else json.dumps(d))
    return str(p)


ONE = {"namespace": "/robot1", "connect": ["tcp/10.0.0.11:7447"]}


@pytest.mark.parametrize("content, says", [
    ("{", 'not JSON (Expecting property name'),
    ([ONE], "write a JSON object of robot id -> ROS settings"),
    ({"1": ONE, "7": ONE}, 'robot "7": world \'paper-office\' has robots 1, 2, 3'),
    ({"1": ONE, "2": {**ONE, "namespace": "/robot2"}}, 'no entry for robot 3; add "3"'),
    ({"1": ONE, "2": ONE, "3": ONE}, "robots 1 and 2 read one topic, /robot1/odom"),
    ({"1": {**ONE, "pose_typ": "pose"}}, 'robot "1": unknown field \'pose_typ\''),
    ({"1": {**ONE, "connect": ["tcp/10.0.0.11"]}}, 'robot "1": connect \'tcp/10.0.0.11\': '
                                                   "the port must be a number"),
])
def test_a_bad_config_file_is_refused_naming_the_file_the_field_and_the_fix(tmp_path, content, says):
    path = _config(tmp_path, content)
    with pytest.raises(ValueError) as e:
        load_robots(path, load_world("paper-office"))
    assert str(e.value).startswith(f"{path}: ") and says in str(e.value), str(e.value)


def test_a_config_file_gives_each_robot_its_ros_side(tmp_path):
    two = {"1": ONE, "2": {"namespace": "/robot2", "connect": ["tcp/10.0.0.12:7447"],
                           "pose_topic": "amcl_pose", "pose_type": "pose",
                           "map_to_world": [1.5, -0.5, 0.0], "max_linear": 0.22}}
    robots = load_robots(_config(tmp_path, two), load_world("paper-office"), 2)
    assert [(r, rc.namespace, rc.connect, rc.pose_type) for r, rc in robots] == [
        (1, "/robot1", ("tcp/10.0.0.11:7447",), "odometry"),
        (2, "/robot2", ("tcp/10.0.0.12:7447",), "pose")]
    assert robots[1][1].map_to_world == (1.5, -0.5, 0.0)


@pytest.mark.timeout(60)
def test_the_command_exits_2_with_one_line_for_a_bad_config_or_a_router_it_cannot_reach(tmp_path):
    from shared.wire.supervise import free_ports, python_cmd

    def run(d):
        path = _config(tmp_path, d)
        out = subprocess.run(python_cmd("posebridge", "paper-office", "--config", path,
                                        "--robots", "1"),
                             capture_output=True, text=True, timeout=30, cwd=tmp_path)
        assert out.returncode == 2 and "Traceback" not in out.stdout + out.stderr
        return path, out.stderr.splitlines()

    path, err = run({"1": {**ONE, "domain": -1}})
    assert err == [f'nashteam posebridge: error: --config {path}: robot "1": domain -1: '
                   "give an integer >= 0"]
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"  # nobody listens there
    _, err = run({"1": {**ONE, "connect": [ep]}})
    assert len(err) == 1 and err[0].startswith(
        f"nashteam posebridge: error: robot 1's router {ep}: cannot open the Zenoh session")


def test_the_bridge_imports_no_physics():
    mods = modules_after("from shared.cli import build_parser\n"
                         "build_parser('posebridge')\n"
                         "import worldsim.posebridge\n")
    bad = sorted(m for m in mods if m.split(".")[0] == "pymunk"
                 or m in ("worldsim.engine", "worldsim.physics", "worldsim.sim"))
    assert bad == []
