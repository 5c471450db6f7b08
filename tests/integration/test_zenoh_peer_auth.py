"""What Zenoh's own usrpwd gives between peers (docs/deployment.md "Keys"): a peer
holding a dictionary admits only a peer with a listed user and password; without
credentials, or with a wrong password, no link opens and nothing is delivered. It
authenticates links, not roles or runs: the team's own keys do that (shared.wire.auth)."""

from __future__ import annotations

import json
import time

import pytest

from shared.wire.supervise import free_ports

zenoh = pytest.importorskip("zenoh")
pytestmark = pytest.mark.timeout(60)


def _cfg(listen: int | None = None, connect: int | None = None, cred: dict | None = None):
    c = zenoh.Config()
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen}"]))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{connect}"]))
    if cred:
        c.insert_json5("transport/auth/usrpwd", json.dumps(cred))
    return c


def test_usrpwd_between_peers_admits_only_listed_users(tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("alice:secret\nbob:hunter2\n")
    (port,) = free_ports(1)
    got: list[bytes] = []
    with zenoh.open(_cfg(listen=port, cred={"user": "alice", "password": "secret",
                                            "dictionary_file": str(users)})) as a:
        a.declare_subscriber("probe/**", lambda s: got.append(s.payload.to_bytes()))
        seen = {}
        for name, cred in (("none", None), ("wrong", {"user": "bob", "password": "nope"}),
                           ("bob", {"user": "bob", "password": "hunter2",
                                    "dictionary_file": str(users)})):
            with zenoh.open(_cfg(connect=port, cred=cred)) as b:
                deadline = time.monotonic() + (3.0 if name == "bob" else 1.0)
                while not list(b.info.peers_zid()) and time.monotonic() < deadline:
                    time.sleep(0.05)
                b.put(f"probe/{name}", name.encode())
                time.sleep(0.3)
                seen[name] = len(list(b.info.peers_zid()))
    assert seen == {"none": 0, "wrong": 0, "bob": 1}
    assert got == [b"bob"]
