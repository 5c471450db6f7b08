"""`nashteam inspect` on a live paper-office team (worldsim paused while inspected)."""

from __future__ import annotations

import json
import subprocess

import msgpack
import pytest

from shared.wire.stagelog import replay
from shared.wire import keys
from shared.wire.messages import Control, encode
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from tests.waiting import wait_until

TEAM = "insp"


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    """A live paper-office team, paused after a few stages: (endpoints, stage log path)."""
    d = tmp_path_factory.mktemp("inspect")
    ports = free_ports(6)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    t = ["--team", TEAM]
    with Supervisor(log_dir=d / "logs", cwd=d) as sup:
        sup.start("worldsim", python_cmd("worldsim", "--world", "paper-office", "--robots", "3",
                                         "--lockstep", "--listen", ep[0], *t)).wait_ready(60)
        co = sup.start("coordinator", python_cmd(
            "coordinator", "--world", "paper-office", "--robots", "3", "--listen", ep[1],
            "--connect", ep[0], "--log", str(d / "stages.log"), "--summary",
            str(d / "summary.json"), *t))
        co.wait_ready(60)
        for i in (1, 2, 3):
            sup.start(f"agent-{i}", python_cmd(
                "agent", "--id", str(i), "--world", "paper-office", "--listen", ep[2 + i],
                "--connect", ep[0], "--connect", ep[1], *t)).wait_ready(60)
        co.wait_line(lambda s: s.startswith("STAGE") and s.split()[1].endswith(".4"), 120)
        with open_session(ZenohArgs(team=TEAM, listen=(ep[2],),
                                    connect=(ep[0], ep[1], ep[3], ep[4], ep[5]))) as s:
            _pause_and_settle(s, d / "stages.log")
            yield ep, d / "stages.log", co
            s.put(keys.control(TEAM, "resume"), encode(Control(sender="test", verb="resume")))
        sup.stop_all()


def _get(s, key: str) -> dict | None:
    for reply in s.get(key, timeout=2.0):
        if reply.ok is not None:
            return msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
    return None


def _pause_and_settle(s, log) -> None:
    """Pause worldsim (the control repeated until its state says paused), then wait
    until the team is at rest: the coordinator and every agent hold the last stage of the
    log, with its digest. A paused world sends no scans, so nothing changes after that."""
    def paused():
        w = _get(s, keys.world_state(TEAM))
        if w is not None and w["paused"]:
            return True
        s.put(keys.control(TEAM, "pause"), encode(Control(sender="test", verb="pause")))
        return False

    wait_until(paused, 30, "worldsim paused", interval=0.2)

    def settled():
        stages = [r for r in replay(log).records if r["type"] == "stage"]
        if not stages:
            return False
        last = stages[-1]
        sid = (last["epoch"], last["stage"])
        c = _get(s, keys.state(TEAM))
        if c is None or (c["epoch"], c["stage"]) != sid or c["stage_digest"] != last["digest"]:
            return False
        for i in (1, 2, 3):
            a = _get(s, keys.agent_state(TEAM, i))
            if a is None or (a["epoch"], a["stage"]) != sid or a["input_digest"] != last["digest"]:
                return False
        return True

    wait_until(settled, 60, "coordinator and agents holding the log's last stage", interval=0.2)


def _inspect(ep, *args, timeout=60):
    cmd = python_cmd("inspect", *args, "--team", TEAM, "--connect", ep[0], "--connect", ep[1])
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.timeout(240)
def test_inspect_json_shows_every_robot_stage_and_visited_set_of_the_log(team):
    ep, log, co = team
    out = _inspect(ep, "--json")
    assert out.returncode == 0, out.stderr
    snap = json.loads(out.stdout)
    last = [r for r in replay(log).records if r["type"] == "stage"][-1]
    c = snap["coordinator"]
    assert (c["epoch"], c["stage"]) == (last["epoch"], last["stage"])
    assert c["stage_digest"] == last["digest"]
    assert set(c["visited"]) >= set(last["visited"])
    assert sorted(c["robots"]) == ["1", "2", "3"] and all(r["alive"] for r in c["robots"].values())
    assert sorted(snap["agents"]) == ["1", "2", "3"]
    for a in snap["agents"].values():
        assert (a["epoch"], a["stage"]) == (last["epoch"], last["stage"])
        assert a["input_digest"] == last["digest"]
    assert snap["digests"]["agree"] is True
    assert sorted(r["id"] for r in snap["world"]["robots"]) == [1, 2, 3]
    assert snap["world"]["paused"] is True
    assert {keys.alive(TEAM, "agent", i) for i in (1, 2, 3)} <= set(snap["alive"])
    assert keys.alive(TEAM, "coordinator") in snap["alive"]
    text = _inspect(ep)
    assert text.returncode == 0 and "digests agree" in text.stdout
    assert f"stage {last['epoch']}:{last['stage']}" in text.stdout


@pytest.mark.timeout(240)
def test_a_narrower_key_expression_returns_only_what_it_selects(team):
    ep, _, _ = team
    one = json.loads(_inspect(ep, keys.agent_state(TEAM, 2), "--json").stdout)
    assert sorted(one["agents"]) == ["2"]
    assert "coordinator" not in one and "world" not in one and "latest" not in one
    st = json.loads(_inspect(ep, keys.all_status(TEAM), "--json").stdout)
    assert set(st["latest"]) == {keys.status(TEAM, i) for i in (1, 2, 3)}
    assert all(v["kind"] == "status" for v in st["latest"].values())
    assert "coordinator" not in st and "agents" not in st and "alive" not in st
    door = json.loads(_inspect(ep, keys.door(TEAM, "d3-6"), "--json").stdout)
    assert list(door["latest"]) == [keys.door(TEAM, "d3-6")]
    assert door["latest"][keys.door(TEAM, "d3-6")]["value"]["open"] is False


@pytest.mark.timeout(120)
def test_an_invalid_key_expression_exits_2_with_a_message(team):
    ep, _, _ = team
    out = _inspect(ep, "nashteam/insp/**/a**b")
    assert out.returncode == 2
    assert "invalid key expression" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.timeout(120)
def test_watch_prints_lines_for_the_live_team(team):
    ep, _, _ = team
    out = _inspect(ep, "--watch", "--json", "--duration", "3")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    joins = {x["key"] for x in lines if x["what"] == "join"}
    assert keys.alive(TEAM, "agent", 1) in joins
