"""`nashteam view --foxglove` on a live paper-office team, seen by a WebSocket client."""

from __future__ import annotations

import base64
import json
import struct
import time

import pytest

from shared.core.worldfile import load_world
from shared.wire.recording import Message, Schema
from shared.wire.supervise import Supervisor, free_ports, python_cmd

websockets = pytest.importorskip("websockets.sync.client")
pytest.importorskip("foxglove")

TEAM = "fox"
ROBOTS = (1, 2, 3)
PER_ROBOT = ("pose", "trail", "scan", "stats", "operators")
TOPICS = ({"/office", "/robots", "/tf", "/log", "/team"}
          | {f"/robot/{r}/{c}" for r in ROBOTS for c in PER_ROBOT})


class _Client:
    """A Foxglove WebSocket client: subscribes to every channel advertised, decodes what
    arrives against the advertised schema."""

    def __init__(self, ws):
        self.ws = ws
        self.channels: dict[int, dict] = {}
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.got: dict[str, list] = {}
        self.ops: list[str] = []

    def pump(self, deadline: float, done) -> None:
        from shared.tools.sceneplot import decode

        while time.monotonic() < deadline and not done(self):
            try:
                frame = self.ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                self._control(json.loads(frame))
                continue
            assert frame[0] == 1, frame[:1]  # message data
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            ch = self.channels[self.subs[sub_id]]
            schema = Schema(ch["schemaName"], ch["schemaEncoding"], ch["schema_bytes"])
            obj = decode(Message(ch["topic"], schema, ch["encoding"], {}, log_time, frame[13:]))
            self.got.setdefault(ch["topic"], []).append(obj)

    def _control(self, msg: dict) -> None:
        self.ops.append(msg["op"])
        if msg["op"] != "advertise":
            return
        subs = []
        for ch in msg["channels"]:
            enc = ch.get("schemaEncoding")
            ch["schema_bytes"] = (base64.b64decode(ch["schema"]) if enc == "protobuf"
                                  else ch["schema"].encode())
            self.channels[ch["id"]] = ch
            sid = len(self.subs) + 1
            self.subs[sid] = ch["id"]
            subs.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


@pytest.mark.timeout(300)
def test_a_foxglove_client_gets_every_channel_of_a_live_team(tmp_path):
    ep = [f"tcp/127.0.0.1:{p}" for p in free_ports(6)]
    t = ["--team", TEAM]
    with Supervisor(log_dir=tmp_path / "logs", cwd=tmp_path) as sup:
        sup.start("worldsim", python_cmd("worldsim", "--world", "paper-office", "--robots", "3",
                                         "--lockstep", "--listen", ep[0], *t)).wait_ready(60)
        sup.start("coordinator", python_cmd(
            "coordinator", "--world", "paper-office", "--robots", "3", "--listen", ep[1],
            "--connect", ep[0], "--log", str(tmp_path / "stages.log"), "--summary",
            str(tmp_path / "summary.json"), *t)).wait_ready(60)
        view = sup.start("view", python_cmd("view", "--foxglove", "--port", "0", "--listen",
                                            ep[2], "--connect", ep[0], "--connect", ep[1], *t))
        ready = view.wait_ready(60)
        url = next(w.split("=", 1)[1] for w in ready.split() if w.startswith("foxglove="))
        with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=20,
                                max_size=None) as ws:
            client = _Client(ws)
            client.pump(time.monotonic() + 5, lambda c: "/office" in c.got)
            for i in ROBOTS:
                sup.start(f"agent-{i}", python_cmd(
                    "agent", "--id", str(i), "--world", "paper-office", "--listen", ep[2 + i],
                    "--connect", ep[0], "--connect", ep[1], *t)).wait_ready(60)
            client.pump(time.monotonic() + 150, lambda c: TOPICS <= set(c.got) and any(
                m["status"] == "complete" for m in c.got["/team"]))
        assert sup.stop_all()["view"] == 0
    served = view.wait_line(lambda x: x.startswith("served "), 10)
    assert "could not" not in served
    assert not [x for x in view.lines if "failed" in x.lower() or "Traceback" in x], view.lines[-5:]
    assert client.ops[0] == "serverInfo"
    assert {c["topic"] for c in client.channels.values()} >= TOPICS
    missing = TOPICS - set(client.got)
    assert not missing, f"no message on {sorted(missing)}"
    kinds = {c["topic"]: c["schemaName"] for c in client.channels.values()}
    assert kinds["/office"] == "foxglove.SceneUpdate" and kinds["/robot/1/scan"] == "foxglove.LaserScan"
    assert kinds["/log"] == "foxglove.Log" and kinds["/robot/2/trail"] == "foxglove.PosesInFrame"
    office = client.got["/office"][-1]
    assert {e.id for e in office.entities} >= {"walls", "furniture", "sector/s1", "door/d3-4"}
    assert all(len(s.ranges) == 8 for r in ROBOTS for s in client.got[f"/robot/{r}/scan"])
    w = load_world("paper-office")
    for r in ROBOTS:
        for p in client.got[f"/robot/{r}/pose"]:
            assert 0 <= p.pose.position.x <= w.width and 0 <= p.pose.position.y <= w.height
    assert client.got["/team"][-1]["visited_count"] == len(w.goal)
    assert any("end complete" in m.message for m in client.got["/log"])
