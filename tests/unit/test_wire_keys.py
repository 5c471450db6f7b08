"""Key parsing and config reading in shared.wire: teams may have any valid name, and a
config file is read by Zenoh's own parser."""

from __future__ import annotations

import pytest
import zenoh

from shared.wire import keys
from shared.wire.transport import MAX_MESSAGE_BYTES, ZenohArgs, file_enables_multicast, make_config


@pytest.mark.parametrize("team", ["default", "robot", "agent", "world", "alive", "door"])
def test_parse_robot_reads_the_id_whatever_the_team_is_called(team):
    assert keys.parse_robot(keys.cmd(team, 7)) == 7
    assert keys.parse_robot(keys.pose(team, 12)) == 12
    assert keys.parse_robot(keys.scan(team, 3)) == 3
    assert keys.parse_robot(keys.event(team, 5)) == 5
    assert keys.parse_robot(keys.status(team, 2)) == 2
    assert keys.parse_robot(keys.stage(team)) is None
    assert keys.parse_robot(keys.door(team, "d1-2")) is None
    assert keys.parse_alive(keys.alive(team, "agent", 4)) == ("agent", "4")
    assert keys.parse_door(keys.door(team, "d1-2")) == "d1-2"


def test_builders_fall_under_their_patterns():
    t = "robot"
    for one, many in ((keys.cmd(t, 1), keys.all_cmds(t)), (keys.pose(t, 1), keys.all_poses(t)),
                      (keys.event(t, 1), keys.all_events(t)), (keys.status(t, 1), keys.all_status(t)),
                      (keys.alive(t, "agent", 1), keys.all_alive(t))):
        assert zenoh.KeyExpr(many).includes(zenoh.KeyExpr(one))
    assert not zenoh.KeyExpr(keys.team_all("robot")).intersects(zenoh.KeyExpr(keys.stage("agent")))


@pytest.mark.parametrize("text,on", [
    ('{ scouting: { multicast: { enabled: true } } }', True),
    ('{ scouting: { multicast: { enabled: false } } }', False),
    ('{ scouting: { multicast: { autoconnect: { router: ["peer"] }, enabled: true } } }', True),
    ('{ scouting: { multicast: { listen: { router: true }, enabled: false } } }', False),
    ('{ "scouting": { "multicast": { "interface": "lo", "enabled": true } } }', True),
    ('// multicast: { enabled: true }\n{ mode: "peer" }', False),
    ('{ mode: "peer" }', False),
])
def test_file_enables_multicast_reads_the_file_as_zenoh_does(tmp_path, text, on):
    f = tmp_path / "z.json5"
    f.write_text(text)
    assert file_enables_multicast(str(f)) is on
    conf = make_config(ZenohArgs(mode="", config_file=str(f)))
    assert conf.get_json("scouting/multicast/enabled") == ("true" if on else "false")


def test_every_session_caps_the_message_size():
    conf = make_config(ZenohArgs())
    assert int(conf.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES


def test_an_inbox_is_bounded_drops_the_oldest_and_counts_it():
    from shared.wire.messages import DropCounter
    from shared.wire.transport import Inbox

    drops = DropCounter()
    box = Inbox(maxlen=3, drops=drops)
    put_a, put_b = box.sink("a"), box.sink("b")
    for i in range(5):
        put_a(i)
    put_b("x")
    assert [x for _, x in box.drain()] == [3, 4, "x"]
    assert box.overflow == {"a": 3} and drops.snapshot() == {"inbox_overflow:a": 3}
    assert box.try_recv() is None


def test_a_quiet_sample_waits_in_the_inbox_without_waking_the_loop():
    """The ROS body's tick: Clock and LaserScan are filed quietly (the loop's bell stays
    silent), the pose rings it, and the loop drains all three in their order."""
    from shared.wire.transport import Inbox

    box = Inbox()
    put = box.sink("ros", quiet=lambda s: s != "pose")
    put("clock")
    put("scan")
    assert not box._bell.is_set()
    put("pose")
    assert box._bell.is_set()
    assert [x for _, x in box.drain()] == ["clock", "scan", "pose"]
