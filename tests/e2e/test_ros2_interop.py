"""nashteam's rmw_zenoh wire format against an implementation we did not write.

zenoh-ros2-sdk (the package index; message definitions given to it from tests/data, as
it would otherwise fetch them at run time) drives worldsim --ros2's robot 1 with a
Twist and watches its odometry follow; it receives the cmd_vel of an agent on a ROS 2
body (robot 2, wall-time pacing: worldsim runs paced, as a real robot would), whose
key and 33-byte attachment it parses; its view of the graph lists the agent's node and
topics; malformed Twists it sends are dropped and counted by worldsim. Type hashes agree between the SDK and rosbags for every type nashteam uses.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from shared.wire import keys, ros2
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session

sdk = pytest.importorskip("zenoh_ros2_sdk")
MSGS = Path(__file__).resolve().parents[1] / "data" / "ros2_msgs"


def _world_drops(session) -> dict:
    import msgpack

    for r in session.get(keys.world_state("default"), timeout=2):
        if r.ok:
            return msgpack.unpackb(r.ok.payload.to_bytes()).get("drops", {})
    return {}


def _until(pred, timeout: float, step=None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if step is not None:
            step()
        if pred():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture
def offline_sdk(monkeypatch, tmp_path):
    """The SDK as a client of a given router, with definitions from tests/data only."""
    from zenoh_ros2_sdk import message_registry, session

    monkeypatch.setenv("ZENOH_CONFIG_OVERRIDE", 'mode="client";scouting/multicast/enabled=false')
    monkeypatch.setenv("ZENOH_ROS2_SDK_CACHE", str(tmp_path / "no-cache"))
    monkeypatch.setattr(message_registry, "_registry", message_registry.MessageRegistry(str(MSGS)))
    monkeypatch.setattr(message_registry, "get_repository_for_package", lambda name: None,
                        raising=False)
    yield sdk
    inst = session.ZenohSession._instance
    session.ZenohSession._instance = None
    if inst is not None:
        inst.session.close()


def test_type_hashes_agree_between_the_sdk_and_rosbags(offline_sdk):
    from zenoh_ros2_sdk.message_registry import get_registry
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive

    reg = get_registry()
    for t in ros2.TYPES:
        path = reg.get_msg_file_path(t)
        assert path is not None and MSGS in path.parents, t  # shipped, not fetched
        text = path.read_text()
        assert get_type_hash(t, text, load_dependencies_recursive(t, text, reg)) == \
            ros2.type_hash(t), t


@pytest.mark.timeout(90)
def test_the_sdk_drives_a_worldsim_robot_and_hears_the_agent(offline_sdk):
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber
    from zenoh_ros2_sdk.attachment import Attachment
    from zenoh_ros2_sdk.discovery import get_topic_info
    from zenoh_ros2_sdk.keyexpr import topic_keyexpr
    from zenoh_ros2_sdk.utils import ros2_to_dds_type

    team, ros, agent_port = free_ports(3)
    ros_ep = f"tcp/127.0.0.1:{ros}"
    with Supervisor() as sup:
        sup.start("worldsim", python_cmd(
            "worldsim", "--world", "paper-office", "--rtf", "1", "--cmd-timeout", "5",
            "--ros2", "--ros-listen", ros_ep, "--listen", f"tcp/127.0.0.1:{team}")).wait_ready(30)
        sup.start("agent", python_cmd(
            "agent", "--id", "2", "--world", "paper-office", "--body", "ros2",
            "--ros-namespace", "/robot2", "--ros-connect", ros_ep,
            "--listen", f"tcp/127.0.0.1:{agent_port}",
            "--connect", f"tcp/127.0.0.1:{team}")).wait_ready(30)
        odom, cmds = [], []
        kw = dict(router_ip="127.0.0.1", router_port=ros)
        ROS2Subscriber("/robot1/odom", "nav_msgs/msg/Odometry", odom.append, **kw)
        ROS2Subscriber("/robot2/cmd_vel", "geometry_msgs/msg/Twist", cmds.append, **kw)
        ses = offline_sdk.session.ZenohSession.get_instance(**kw)
        raw = []
        want = topic_keyexpr(0, "/robot2/cmd_vel", ros2_to_dds_type("geometry_msgs/msg/Twist"),
                             ros2.type_hash(ros2.TWIST))
        ses.session.declare_subscriber(want, lambda s: raw.append(
            (str(s.key_expr), s.attachment.to_bytes() if s.attachment else b"")))
        pub = ROS2Publisher("/robot1/cmd_vel", "geometry_msgs/msg/Twist", **kw)
        v3 = ses.store.types["geometry_msgs/msg/Vector3"]
        drive = lambda: pub.publish(linear=v3(x=0.3, y=0.0, z=0.0),  # noqa: E731
                                    angular=v3(x=0.0, y=0.0, z=0.0))
        assert _until(lambda: any(m.twist.twist.linear.x > 0.25 for m in odom), 20, drive), \
            f"robot 1 never followed the SDK's Twist: {[m.twist.twist.linear.x for m in odom][-5:]}"
        assert _until(lambda: len(cmds) >= 3 and len(raw) >= 3, 10)
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in cmds)  # no stage: still
        atts = [Attachment.from_bytes(a) for _, a in raw[:3]]
        assert {k for k, _ in raw} == {want} and all(len(a) == 33 for _, a in raw)
        assert [a.sequence_id for a in atts] == sorted({a.sequence_id for a in atts})
        assert len({a.gid for a in atts}) == 1 and len(atts[0].gid) == 16
        # malformed Twists (bad CDR; no attachment) are dropped and counted by worldsim
        bad_key = topic_keyexpr(0, "/robot1/cmd_vel", ros2_to_dds_type("geometry_msgs/msg/Twist"),
                                ros2.type_hash(ros2.TWIST))
        ses.session.put(bad_key, b"\x00\x01\x00\x00junk", attachment=bytes(33))
        ses.session.put(bad_key, ros2.encode(ros2.twist(1.0, 0.0), ros2.TWIST))
        with open_session(ZenohArgs(connect=(f"tcp/127.0.0.1:{team}",))) as obs:
            assert _until(lambda: _world_drops(obs).get("ros:cmd_vel") == 2, 10), _world_drops(obs)
        for topic, side in (("/robot2/cmd_vel", "publishers"), ("/robot2/scan", "subscribers"),
                            ("/robot2/odom", "subscribers")):
            info = get_topic_info(topic, verbose=True, **kw)
            ends = getattr(info, side)
            assert ("nashteam_agent", "/robot2") in {(e.node_name, e.node_namespace) for e in ends}, \
                (topic, ends)
        codes = sup.stop_all()
    assert codes == {"worldsim": 0, "agent": 0}
