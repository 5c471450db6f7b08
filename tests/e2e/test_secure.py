"""The secure deployment (deploy/make-secure.py: usrpwd authentication and a per-role
access-control list on the router), started through the deploy scripts: the team
completes; a session without credentials cannot connect; an agent's credentials cannot
publish a stage, the end or another robot's events and commands (the router drops those
puts silently: a subscriber with the coordinator's credentials never receives them)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from shared.wire.supervise import Supervisor, free_ports
from shared.wire.transport import ZenohArgs, open_session

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
TEAM = "sec"


def make_secure(out: Path, router: str, *extra: str) -> Path:
    """deploy/make-secure.py into `out` for team sec, robots 1..3."""
    subprocess.run([sys.executable, str(DEPLOY / "make-secure.py"), "--out", str(out),
                    "--team", TEAM, "--robots", "3", "--router", router, *extra],
                   check=True, capture_output=True, text=True, timeout=60)
    return out


def as_role(conf_dir: Path, role: str) -> ZenohArgs:
    return ZenohArgs(team=TEAM, mode="", config_file=str(conf_dir / f"{role}.json5"))


@pytest.mark.timeout(240)
def test_secure_team_completes_and_the_acl_drops_forged_puts(tmp_path):
    port, = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    conf = make_secure(tmp_path / "secure", ep)
    users = (conf / "users.txt").read_text().splitlines()
    assert {u.split(":")[0] for u in users} >= {"worldsim", "coordinator", "agent-1", "agent-3"}
    assert (conf / "users.txt").stat().st_mode & 0o077 == 0
    env = {"NASHTEAM": str(Path(sys.executable).parent / "nashteam"), "TEAM": TEAM,
           "ZENOH_CONFIG_DIR": str(conf)}
    with Supervisor(env=env, cwd=tmp_path, log_dir=tmp_path / "logs") as sup:
        router = sup.start("router", [str(DEPLOY / "router.sh")])
        ready = router.wait_ready(60)
        assert "acl=1" in ready and ep in ready, ready

        # no credentials, or a wrong password: no session at all
        for extra in ({}, {"transport/auth/usrpwd/user": "agent-1",
                           "transport/auth/usrpwd/password": "wrong"}):
            with pytest.raises(zenoh.ZError):
                open_session(ZenohArgs(team=TEAM, mode="client", connect=(ep,), extra=extra))

        got: list[tuple[str, bytes]] = []
        tokens: list[str] = []
        arrived = threading.Event()

        def on_sample(s) -> None:
            got.append((str(s.key_expr), s.payload.to_bytes()))
            if s.payload.to_bytes() == b"control":
                arrived.set()

        with open_session(as_role(conf, "coordinator")) as mon:
            mon.declare_subscriber(f"nashteam/{TEAM}/**", on_sample)
            mon.liveliness().declare_subscriber(
                f"nashteam/{TEAM}/alive/**", lambda s: tokens.append(str(s.key_expr)),
                history=True)
            sup.start("worldsim", [str(DEPLOY / "worldsim.sh"), "--robots", "3"]).wait_ready(60)
            co = sup.start("coordinator", [str(DEPLOY / "coordinator.sh"), "--robots", "3",
                                           "--log", str(tmp_path / "stages.log"),
                                           "--summary", str(tmp_path / "summary.json")])
            co.wait_ready(60)
            for i in (1, 2, 3):
                sup.start(f"agent-{i}", [str(DEPLOY / "agent.sh"), str(i), "--quiet"])
            for i in (1, 2, 3):
                sup.get(f"agent-{i}").wait_ready(60)

            # an agent's credentials, used for what only others may publish
            forged = ["stage", "end", "agent/2/event", "agent/2/status",
                      "world/robot/2/cmd", "world/robot/1/pose", "world/control/pause"]
            with open_session(as_role(conf, "agent-1")) as evil:
                fake_token = evil.liveliness().declare_token(f"nashteam/{TEAM}/alive/agent/9")
                for k in forged:
                    evil.put(f"nashteam/{TEAM}/{k}", b"forged")
                evil.put(f"nashteam/{TEAM}/agent/1/probe", b"control")  # its own: allowed
                assert arrived.wait(30), "the allowed put never arrived"
                fake_token.undeclare()
            # the observer may read but not write, not even under an agent's id
            with open_session(as_role(conf, "observer")) as obs:
                obs.put(f"nashteam/{TEAM}/stage", b"forged")
                obs.put(f"nashteam/{TEAM}/agent/1/probe", b"forged")

            co.wait_line(lambda s: s.startswith("END"), 150)
            assert co.proc.wait(timeout=30) == 0
            bad = [k for k, p in got if p == b"forged"]
            assert bad == [], bad
            assert sum(1 for _, p in got if p == b"control") == 1
            assert f"nashteam/{TEAM}/alive/agent/9" not in tokens
            # the team's own traffic did flow through the ACL
            assert any(k.endswith("/stage") for k, _ in got)
            assert any(k.endswith("/world/robot/3/pose") for k, _ in got)
            assert f"nashteam/{TEAM}/alive/agent/2" in tokens
            # presence beats pass the ACL both ways (else members go SILENT after 5 s)
            assert any(k == f"nashteam/{TEAM}/beat/coordinator" for k, _ in got)
            assert any(k == f"nashteam/{TEAM}/agent/3/beat" for k, _ in got)
        codes = sup.stop_all()
    assert all(c == 0 for c in codes.values()), codes
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert len(summary["visited"]) == 12
    assert summary["disagreements"] == []


@pytest.mark.timeout(120)
def test_tls_router_needs_the_ca_and_credentials(tmp_path):
    """deploy/make-certs.sh + make-secure.py --tls: a client with the CA and its password
    exchanges data over tls/; without the CA, or without the password, it cannot connect."""
    certs = tmp_path / "certs"
    subprocess.run([str(DEPLOY / "make-certs.sh"), str(certs), "localhost", "127.0.0.1"],
                   check=True, capture_output=True, text=True, timeout=60)
    port, = free_ports(1)
    ep = f"tls/127.0.0.1:{port}"
    conf = make_secure(tmp_path / "secure", ep, "--tls", str(certs))
    with Supervisor(cwd=tmp_path) as sup:
        router = sup.start("router", [sys.executable, "-m", "shared.cli", "router",
                                      "--config", str(conf / "router.json5")])
        assert ep in router.wait_ready(60)
        got = threading.Event()
        with open_session(as_role(conf, "coordinator")) as co, \
                open_session(as_role(conf, "agent-2")) as ag:
            co.declare_subscriber(f"nashteam/{TEAM}/agent/2/event", lambda s: got.set())
            link = ag.info.links()[0]
            assert link.dst.startswith("tls/"), link
            # a subscriber declared just now needs a moment to reach the router
            for _ in range(100):
                ag.put(f"nashteam/{TEAM}/agent/2/event", b"x")
                if got.wait(0.1):
                    break
            assert got.is_set()
        creds = {"transport/auth/usrpwd/user": "agent-2",
                 "transport/auth/usrpwd/password":
                     dict(u.split(":", 1) for u in (conf / "users.txt").read_text().split())["agent-2"]}
        with pytest.raises(zenoh.ZError):  # the password but not the CA
            open_session(ZenohArgs(team=TEAM, mode="client", connect=(ep,), extra=creds))
        with pytest.raises(zenoh.ZError):  # the CA but no password
            open_session(ZenohArgs(team=TEAM, mode="client", connect=(ep,), extra={
                "transport/link/tls/root_ca_certificate": str(certs / "ca.pem")}))
        assert sup.stop_all() == {"router": 0}


def _settled_sid(session, timeout: float = 20.0, quiet: float = 0.6) -> tuple[int, int]:
    """The coordinator's stage once it stayed the same for `quiet` s (world paused)."""
    import msgpack
    import time

    last, since, deadline = None, time.monotonic(), time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = [msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
               for r in session.get(f"nashteam/{TEAM}/state", timeout=2.0) if r.ok is not None]
        sid = (got[0]["epoch"], got[0]["stage"]) if got and got[0]["stage"] else None
        if sid != last:
            last, since = sid, time.monotonic()
        elif sid is not None and time.monotonic() - since >= quiet:
            return sid
        time.sleep(0.1)
    raise AssertionError("the stage did not settle while the world was paused")


@pytest.mark.timeout(300)
def test_secure_team_with_keys_drops_a_robots_forgeries_of_its_own(tmp_path):
    """The secure router plus KEY_DIR: agent 1's own credentials and its own key fake its
    events (sectors it is not in) and, without the key, events the router lets through;
    stages and ends under its credentials never pass the router. The team completes with
    the visited set the poses show; the coordinator counted exactly what was sent."""
    from shared.core.stage import StageInput
    from shared.wire.auth import Keyring
    from shared.wire.messages import Control, End, Event, Pose, Stage, decode, encode

    port, = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    conf = make_secure(tmp_path / "secure", ep)
    kdir = tmp_path / "keys"
    nashteam = str(Path(sys.executable).parent / "nashteam")
    subprocess.run([nashteam, "keys", "--out", str(kdir), "--team", TEAM], check=True,
                   capture_output=True, timeout=60)
    ring = {r: Keyring.load(kdir / f"{r}.key") for r in ("observer", "operator", "agent-1")}
    env = {"NASHTEAM": nashteam, "TEAM": TEAM, "ZENOH_CONFIG_DIR": str(conf), "KEY_DIR": str(kdir)}
    seen: list[tuple[str, bytes, bytes | None]] = []
    lock = threading.Lock()

    def on_sample(s) -> None:
        with lock:
            seen.append((str(s.key_expr), s.payload.to_bytes(),
                         s.attachment.to_bytes() if s.attachment is not None else None))

    def real(kind: str, sender: str) -> list[bytes]:
        with lock:
            return [p for k, p, a in seen if k.endswith("/" + kind) and a is not None
                    and ring["observer"].check_raw(k, p, a, sender)]

    with Supervisor(env=env, cwd=tmp_path, log_dir=tmp_path / "logs") as sup:
        sup.start("router", [str(DEPLOY / "router.sh")]).wait_ready(60)
        with open_session(as_role(conf, "observer")) as mon:
            mon.declare_subscriber(f"nashteam/{TEAM}/**", on_sample)
            sup.start("worldsim", [str(DEPLOY / "worldsim.sh"), "--robots", "3"]).wait_ready(60)
            co = sup.start("coordinator", [str(DEPLOY / "coordinator.sh"), "--robots", "3",
                                           "--log", str(tmp_path / "stages.log"),
                                           "--summary", str(tmp_path / "summary.json")])
            co.wait_ready(60)
            for i in (1, 2, 3):
                sup.start(f"agent-{i}", [str(DEPLOY / "agent.sh"), str(i), "--quiet"])
            co.wait_line(lambda s: s.startswith("STAGE"), 60)
            with open_session(as_role(conf, "operator")) as op, \
                    open_session(as_role(conf, "agent-1")) as evil:
                def control(verb: str) -> None:
                    k, p = f"nashteam/{TEAM}/world/control/{verb}", encode(Control("operator", verb))
                    op.put(k, p, attachment=ring["operator"].tag(k, p, ("worldsim",)))

                control("pause")
                sid = _settled_sid(mon)
                si = next(StageInput.decode(m.input) for m in map(lambda p: decode(p, Stage),
                          reversed(real("stage", "coordinator"))) if (m.epoch, m.stage) == sid)
                here = next(m.vertex for m in si.members if m.robot == 1)
                claims = [g for g in si.goal if g != here][:5]
                ek = f"nashteam/{TEAM}/agent/1/event"
                own = [encode(Event("1", 1, sid[0], sid[1], "done", v, 0, 0)) for v in claims]
                bare = [encode(Event("1", 1, sid[0], sid[1], "vertex", v, 0, 0)) for v in claims[:3]]
                for p in own:
                    evil.put(ek, p, attachment=ring["agent-1"].tag(ek, p, ("coordinator",)))
                for p in bare:
                    evil.put(ek, p)
                stage = encode(Stage("coordinator", sid[0] + 50, 1, "start", si.encode()))
                end = encode(End("coordinator", sid[0], sid[1], "complete", si.goal, ()))
                evil.put(f"nashteam/{TEAM}/stage", stage)
                evil.put(f"nashteam/{TEAM}/end", end)
                import time
                time.sleep(0.5)
                control("resume")
            co.wait_line(lambda s: s.startswith("END"), 150)
            assert co.proc.wait(timeout=30) == 0
            with lock:
                payloads = {p for _, p, _ in seen}
            true_visited = {decode(p, Pose).vertex for p in real("pose", "worldsim")}
        codes = sup.stop_all()
    summary = json.loads((tmp_path / "summary.json").read_text())
    drops = summary["drops"]
    print(f"\nsecure + keys: own {len(own)}, unsigned {len(bare)}; coordinator drops {drops}")
    assert all(c == 0 for c in codes.values()), codes
    assert all(p in payloads for p in own + bare)  # the router let agent 1's own key through
    assert stage not in payloads and end not in payloads  # ... and never its stage or end
    assert summary["status"] == "complete"
    assert set(summary["visited"]) == true_visited & set(summary["goal"]) == set(summary["goal"])
    assert drops.get("event_vertex_mismatch", 0) == len(own)
    assert drops.get("auth:event", 0) == len(bare)
