"""shared.wire.ros2: rmw_zenoh's keys, tokens, attachments and CDR (docs/ros2.md)."""

from __future__ import annotations

import pytest

from shared.wire.messages import Ack, Clock, DecodeError, decode, encode
from tests.imports import modules_after


def test_an_agent_on_the_worldsim_body_never_imports_rosbags():
    mods = modules_after(
        "from agent.node import AgentConfig, Agent, run_agent\n"
        "from agent.body import make_body\n"
        "from shared.wire.transport import ZenohArgs\n"
        "from tests.integration.inprocess import _Session\n"
        "from shared.wire.messages import DropCounter\n"
        "import shared.commands.agent, worldsim.sim\n"
        "b = make_body(AgentConfig(1, ZenohArgs()), None, _Session(), DropCounter())\n"
        "b.command(0, 0.0, 0.0, 0, 0)\n"
        "assert type(b).__name__ == 'WorldsimBody', type(b).__name__\n")
    bad = sorted(m for m in mods if m.split(".")[0] in ("rosbags", "zenoh_ros2_sdk")
                 or m in ("agent.ros2body", "shared.wire.ros2"))
    assert bad == []


pytest.importorskip("rosbags")
from shared.wire import ros2  # noqa: E402


def test_data_keys_and_tokens_follow_rmw_zenoh():
    h = ros2.type_hash(ros2.TWIST)
    assert h.startswith("RIHS01_") and len(h) == 7 + 64
    assert ros2.data_key(0, "/robot1/cmd_vel", ros2.TWIST) == \
        f"0/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{h}"
    assert ros2.data_key(3, "/scan", ros2.LASER_SCAN, humble=True) == \
        "3/scan/sensor_msgs::msg::dds_::LaserScan_/TypeHashNotSupported"
    assert ros2.fq_name("/robot1", "scan") == "/robot1/scan"
    assert ros2.fq_name("/", "scan") == "/scan" and ros2.fq_name("/robot1", "/clock") == "/clock"
    assert ros2.node_token(0, "abc", 0, "/robot1", "nashteam_agent") == \
        "@ros2_lv/0/abc/0/0/NN/%/%robot1/nashteam_agent"
    tok = ros2.entity_token(0, "abc", 0, 2, "MS", "/robot1", "n", "/robot1/scan",
                            ros2.LASER_SCAN, ros2.qos_string())
    assert tok.endswith(f"/MS/%/%robot1/n/%robot1%scan/sensor_msgs::msg::dds_::LaserScan_/"
                        f"{ros2.type_hash(ros2.LASER_SCAN)}/::,10:,:,:,,")
    got = ros2.parse_token(tok)
    assert (got["kind"], got["namespace"], got["topic"], got["entity_id"]) == \
        ("MS", "/robot1", "/robot1/scan", "2")
    assert ros2.parse_token("nashteam/t/alive/agent/1") is None


def test_the_attachment_is_33_bytes_and_a_bad_one_is_refused():
    gid = bytes(range(16))
    att = ros2.pack_attachment(7, 123456789, gid)
    assert len(att) == 33 and att[16] == 16
    assert ros2.parse_attachment(att) == (7, 123456789, gid)
    for bad in (None, b"", att[:-1], att[:16] + b"\x0f" + att[17:]):
        with pytest.raises(DecodeError):
            ros2.parse_attachment(bad)


def test_cdr_round_trips_and_garbage_raises_decode_error():
    m = ros2.odometry(12.35, "map", "robot1/base_link", 1.5, -2.25, 3.0, 0.2, -0.1)
    raw = ros2.encode(m, ros2.ODOMETRY)
    assert raw[:2] == b"\x00\x01"  # CDR, little endian
    x, y, th, st = ros2.planar_pose(ros2.decode(raw, ros2.ODOMETRY))
    assert (x, y, st) == (1.5, -2.25, 12_350_000_000) and th == pytest.approx(3.0)
    for bad in (b"", b"\x00\x01\x00\x00", raw[:40], b"\x07" + raw[1:], b"x" * (2 << 20)):
        with pytest.raises(DecodeError):
            ros2.decode(bad, ros2.ODOMETRY)
    s = ros2.laser_scan(0.05, "f", [1.0] * 8, 4.0)
    back = ros2.decode(ros2.encode(s, ros2.LASER_SCAN), ros2.LASER_SCAN)
    assert list(back.ranges) == [1.0] * 8 and back.angle_increment == pytest.approx(0.785398, 1e-6)


def test_clock_and_ack_messages_validate():
    c = decode(encode(Clock("worldsim", 5, 0.25, 1, 3, "")), Clock)
    assert (c.tick, c.t, c.epoch, c.stage) == (5, 0.25, 1, 3)
    assert decode(encode(Ack("2", 2, 5, 9, 1, 3)), Ack).seq == 9
    with pytest.raises(DecodeError):
        decode(encode(Ack("1", 2, 5, 9)), Ack)  # sent for another robot
    with pytest.raises(DecodeError):
        decode(encode(Ack("2", 2, 5, -1)), Ack)


@pytest.mark.parametrize("field, value, says", [
    ("domain", "0", "domain \"0\": give an integer >= 0"),
    ("connect", "tcp/1.2.3.4:7447", "connect \"tcp/1.2.3.4:7447\": give a list of endpoints"),
    ("map_to_world", [1, 2], "map_to_world [1, 2]: give [dx, dy, dtheta]"),
    ("humble", 1, "humble 1: give true or false"),
    ("max_linear", None, "max_linear null: give a number"),
    ("pose_type", "amcl", "pose_type 'amcl': give \"odometry\""),
    ("pose_topik", "odom", "unknown field 'pose_topik'; the fields are namespace, domain"),
])
def test_a_robots_ros_settings_name_the_bad_field_and_the_fix(field, value, says):
    with pytest.raises(ValueError) as e:
        ros2.RosBodyConfig.parse({field: value}, "bridge.json: robot \"1\"")
    assert str(e.value).startswith(f"bridge.json: robot \"1\": {says}")
    ok = ros2.RosBodyConfig.parse({"connect": ["tcp/10.0.0.2:7447"], "map_to_world": [1, 2, 0]},
                                  namespace="/robot2")
    assert (ok.connect, ok.map_to_world, ok.namespace) == (("tcp/10.0.0.2:7447",), (1, 2, 0),
                                                           "/robot2")


def test_refilled_sensor_messages_are_the_messages_built_anew():
    """worldsim refills one LaserScan and one Odometry a robot every tick: each refill
    serialises to the bytes of the message built from scratch with the same values."""
    import math
    import random

    rng = random.Random(3)
    sensors = ros2.Sensors("robot4/base_scan", "map", "robot4/base_link", 8, 4.0, 0.05)
    for _ in range(50):
        t = rng.choice([0.0, rng.uniform(0, 1e5), 12.349999999])
        rays = [rng.choice([rng.uniform(0, 4), 4.0, 0.0]) for _ in range(8)]
        x, y, th = rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-math.pi, math.pi)
        v, w = rng.uniform(-1, 1), rng.uniform(-3, 3)
        assert ros2.encode(sensors.fill_scan(t, rays), ros2.LASER_SCAN) == ros2.encode(
            ros2.laser_scan(t, "robot4/base_scan", rays, 4.0, scan_time=0.05), ros2.LASER_SCAN)
        assert ros2.encode(sensors.fill_odom(t, x, y, th, v, w), ros2.ODOMETRY) == ros2.encode(
            ros2.odometry(t, "map", "robot4/base_link", x, y, th, v, w), ros2.ODOMETRY)
