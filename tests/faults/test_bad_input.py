"""Bad input on every key the processes listen to: dropped and counted, never a crash,
never a wrong stage. Outsiders' tokens with unknown ids are ignored and counted.

Forgeries that are indistinguishable from a real process's messages (a well-formed
stage signed "coordinator", a cmd for the current tick) are the secure deployment's job
(router ACL: only the coordinator may publish stages); see docs/faults.md."""

from __future__ import annotations

import threading

import msgpack
import pytest

from shared.wire.stagelog import replay
from shared.wire import keys
from shared.core.logsim import simulate
from shared.core.stage import StageInput
from shared.wire.messages import (Cmd, Control, End, Event, Pose, Scan, Stage, Status, decode,
                             encode)
from shared.core.worldfile import load_world
from tests.faults.harness import Team

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]


def _bad(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def _bad_payloads(team: str, stage_msgs: list[bytes]) -> list[tuple[str, bytes]]:
    """(key, payload) pairs: every one of them must be dropped by its receiver."""
    garbage = [b"", b"\x00\xff\xfe garbage", b"\xc1", _bad([1, 2, 3]), b"{json: 1}" * 50]
    out: list[tuple[str, bytes]] = []
    every = [keys.stage(team), keys.end(team), keys.status(team, 1), keys.event(team, 1),
             keys.cmd(team, 1), keys.control(team, "door"), keys.pose(team, 1),
             keys.scan(team, 1)]
    for k in every:
        out += [(k, g) for g in garbage]
    pose = Pose("worldsim", 1, 1.0, 5, 1.0, 1.0, 0.0, "s4")
    scan = Scan("worldsim", 1, 1.0, 5, (1.0,) * 8, 1.0, 1.0, 0.0, "s4")
    ev = Event("1", 1, 1, 1, "done", "s4", 0, 0)
    st = Status("1", 1, 1, 1, "s4", "W()", "x", "y", ())
    cmd = Cmd("1", 1, 10**9, 0.3, 0.0, 1, 1)
    for m in (pose, scan, ev, st, cmd):  # wrong schema versions and kinds
        d = msgpack.unpackb(encode(m), raw=False)
        k = {"pose": keys.pose(team, 1), "scan": keys.scan(team, 1), "event": keys.event(team, 1),
             "status": keys.status(team, 1), "cmd": keys.cmd(team, 1)}[m.KIND]
        out += [(k, _bad({**d, "v": 2})), (k, _bad({**d, "v": "1"})), (k, _bad({**d, "kind": "end"})),
                (k, _bad({**d, "extra": 1})), (k, _bad({x: y for x, y in d.items() if x != "sender"}))]
    # out-of-range values
    out += [(keys.pose(team, 1), _bad({**msgpack.unpackb(encode(pose)), "robot": 0})),
            (keys.pose(team, 1), _bad({**msgpack.unpackb(encode(pose)), "tick": -1})),
            (keys.pose(team, 1), _bad({**msgpack.unpackb(encode(pose)), "x": float("nan")})),
            (keys.scan(team, 1), _bad({**msgpack.unpackb(encode(scan)), "ranges": [1.0] * 7})),
            (keys.scan(team, 1), _bad({**msgpack.unpackb(encode(scan)), "ranges": [-1.0] * 8})),
            (keys.cmd(team, 1), _bad({**msgpack.unpackb(encode(cmd)), "vel": float("inf")})),
            (keys.event(team, 1), _bad({**msgpack.unpackb(encode(ev)), "event": "teleported"})),
            (keys.control(team, "door"), encode(Control("test", "explode"))),
            (keys.control(team, "door"), encode(Control("test", "door", "d99-98", False)))]
    # unknown robot ids
    out += [(keys.pose(team, 99), encode(Pose("worldsim", 99, 1.0, 5, 1.0, 1.0, 0.0, "s4"))),
            (keys.event(team, 99), encode(Event("99", 99, 1, 1, "done", "s4", 0, 0))),
            (keys.status(team, 99), encode(Status("99", 99, 1, 1, "s4", "W()", "", "", ()))),
            (keys.cmd(team, 99), encode(Cmd("99", 99, 0, 0.5, 0.0)))]
    # claiming another robot's id (key says 1, body says 2) and the wrong sender role
    out += [(keys.event(team, 1), encode(Event("2", 2, 1, 1, "done", "s4", 0, 0))),
            (keys.status(team, 1), encode(Status("2", 2, 1, 1, "s4", "W()", "", "", ()))),
            (keys.cmd(team, 1), encode(Cmd("2", 2, 0, 0.5, 0.0))),
            (keys.pose(team, 1), encode(Pose("worldsim", 2, 1.0, 5, 1.0, 1.0, 0.0, "s9"))),
            (keys.pose(team, 1), encode(Pose("worldsim", 1, 1.0, 5, 1.0, 1.0, 0.0, "nowhere"))),
            (keys.scan(team, 1), encode(Scan("worldsim", 2, 1.0, 5, (1.0,) * 8, 1, 1, 0, "s9"))),
            (keys.scan(team, 1), encode(Scan("intruder", 1, 1.0, 5, (1.0,) * 8, 1, 1, 0, "s4"))),
            (keys.end(team), encode(End("intruder", 1, 1, "complete", (), ()))),
            (keys.stage(team), encode(Stage("intruder", 1, 1, "start", b"\x00")))]
    # stale and future stage ids: events for stage 0.1 and 99.1 from a member
    out += [(keys.event(team, 1), encode(Event("1", 1, 0, 1, "done", "s4", 0, 0))),
            (keys.event(team, 1), encode(Event("1", 1, 99, 1, "done", "s4", 0, 0))),
            (keys.cmd(team, 1), encode(Cmd("1", 1, 10**9, 0.5, 0.0, 99, 1)))]
    for raw in stage_msgs[:1]:  # a real stage replayed later (stale) and re-headed (future)
        m = decode(raw, Stage)
        out += [(keys.stage(team), raw),
                (keys.stage(team), encode(Stage("coordinator", 99, 1, m.reason, m.input, m.tick))),
                (keys.stage(team), encode(Stage("coordinator", m.epoch, m.stage, m.reason,
                                                m.input[:-3], m.tick)))]
    return out


def is_real_stage(raw: bytes) -> bool:
    """Whether a sample on the stage key is one the coordinator sent, not one of the
    forgeries `_bad_payloads` makes from it: it decodes, is signed "coordinator", its
    input decodes and names the envelope's own (epoch, stage). A truncated input, a real
    input re-headed to another epoch and an intruder's stage are not."""
    try:
        m = decode(raw, Stage)
        si = StageInput.decode(m.input)
    except Exception:  # any decoding failure: not a real stage
        return False
    return m.sender == "coordinator" and (si.epoch, si.stage) == (m.epoch, m.stage)


def test_bad_input_on_every_key_is_dropped_and_counted_and_table1_still_holds(tmp_path):
    world = load_world("paper-office")
    expected = simulate(world, "event").sequences()
    with Team(tmp_path) as team:
        team.start(agents=False)
        t = team.team
        stage_msgs: list[bytes] = []
        statuses: list[tuple[int, Status]] = []
        lock = threading.Lock()

        def on_stage(s):  # real stages only (our own bad ones arrive here too)
            raw = s.payload.to_bytes()
            if is_real_stage(raw):
                with lock:
                    stage_msgs.append(raw)

        def on_status(s):
            try:
                m = decode(s.payload.to_bytes(), Status)
            except Exception:
                return
            with lock:
                statuses.append((keys.parse_robot(str(s.key_expr)), m))

        team.subscribe(keys.stage(t), on_stage)
        team.subscribe(keys.all_status(t), on_status)
        outsiders = [team.session.liveliness().declare_token(keys.alive(t, "agent", x))
                     for x in ("99", "0", "abc", "007")]
        stop = threading.Event()
        rounds = [0]

        def flood():
            while not stop.is_set():
                with lock:
                    got = list(stage_msgs)
                for k, p in _bad_payloads(t, got):
                    team.put(k, p)
                rounds[0] += 1
                stop.wait(0.05)

        th = threading.Thread(target=flood, daemon=True)
        th.start()
        try:
            co = team.wait_for(lambda: (lambda d: d if {"pose_decode", "event_decode",
                                                        "status_decode", "event_foreign",
                                                        "status_foreign", "pose_foreign",
                                                        "pose_unknown_robot", "pose_bad_vertex"}
                                        <= set(d["drops"]) else None)(team.coordinator_state()),
                               20, "coordinator drop counts")
            for rid in team.robot_ids:
                team.start_role("agent", rid, wait=False)
            for rid in team.robot_ids:
                team.child("agent", rid).wait_ready(30)
            team.wait_stage(timeout=30)
            ag = team.wait_for(lambda: (lambda d: d if {"stage", "scan", "end"} <= set(d["drops"])
                                        and any(k.startswith("stage-") for k in d["drops"])
                                        else None)(team.agent_state(1)), 20, "agent 1 drop counts")
            co = team.coordinator_state()
            end = team.wait_end(120)
        finally:
            stop.set()
            th.join(5)
        ws = team.world_state()
        for tok in outsiders:
            tok.undeclare()
        print(f"\n{rounds[0]} rounds of {len(_bad_payloads(t, stage_msgs))} bad samples;\n"
              f"coordinator drops {co['drops']}, ignored ids {co['ignored_ids']};\n"
              f"agent 1 drops {ag['drops']};\nworldsim drops {ws['drops']}")
        for name in ("coordinator", "agent-1", "agent-2", "agent-3", "worldsim"):
            assert not any("Traceback" in ln.text for ln in team.lines if ln.name == name), name
        assert team.alive("worldsim")
        for r in team.robot_ids:
            assert team.exit_code("agent", r) == 0
        assert team.exit_code("coordinator") == 0
    assert end.status == "complete" and end.visited == end.goal
    assert {"cmd:malformed", "cmd:wrong-robot", "cmd:future", "control:malformed",
            "control:unknown-door"} <= set(ws["drops"])
    assert {"event_unknown_robot", "status_unknown_robot", "event_stale", "event_future"} \
        <= set(co["drops"])
    assert set(co["ignored_ids"]) >= {"99", "0", "abc", "007"}
    # never a wrong stage: every stage is one the coordinator logged, in order, and the
    # operators are Table 1's (the logical simulator's event mode)
    logged = {r["digest"] for r in replay(tmp_path / "stages.log").records if r["type"] == "stage"}
    per: dict[int, dict] = {r: {} for r in expected}
    for key_robot, st in statuses:
        if key_robot == st.robot and st.robot in per and st.mode == "run" and st.input_digest:
            assert st.input_digest in logged, st
            per[st.robot][(st.epoch, st.stage)] = st.action
    seqs = {}
    for r, by in per.items():
        seq: list[str] = []
        for sid in sorted(by):
            if not seq or seq[-1] != by[sid]:
                seq.append(by[sid])
        seqs[r] = seq
    assert seqs == expected
