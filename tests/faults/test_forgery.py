"""Forgeries against the default `nashteam run` (peer mode, no flag), as an attacker on
the same loopback would send them: a forged end, a stage with a higher id, done events
naming unvisited sectors, door-failed events, a pause, liveliness tokens, a recording of
an earlier run replayed, and a robot faking its own events with its own key. The team
completes with the visited set the poses show; a probe subscriber saw every forged
sample arrive; each receiver's drop counter rose by exactly the number sent."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from shared.core.stage import StageInput
from shared.core.worldfile import load_world
from shared.wire import keys
from shared.wire.auth import Keyring
from shared.wire.messages import Control, End, Event, Pose, Stage, decode, encode
from shared.wire.supervise import python_cmd
from shared.wire.transport import ZenohArgs, open_session
from tests.faults.harness import child_pids

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]

TEAM = "default"


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def _endpoints(launcher: int) -> list[str]:
    """Where the run's worldsim and coordinator listen (read from their command lines,
    as anyone on the host can with ps)."""
    out = []
    for pid in child_pids(launcher):
        args = _cmdline(pid)
        if "--listen" in args and ("worldsim" in args or "coordinator" in args):
            out.append(args[args.index("--listen") + 1])
    return out


class _Run:
    def __init__(self, tmp: Path, world: str, name: str):
        self.dir = tmp / name
        self.proc = subprocess.Popen(
            python_cmd("run", world, "--run-dir", str(self.dir), "--no-report", "--timeout", "200"),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp,
            start_new_session=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip())
                self._cond.notify_all()

    def wait_line(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for ln in self.lines:
                    if ln.startswith(prefix):
                        return ln
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise AssertionError(f"no {prefix!r} line: {self.lines[-15:]}")
                self._cond.wait(0.2)

    def finish(self, timeout: float = 200) -> int:
        try:
            return self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)

    def drops(self, name: str) -> dict:
        for ln in (self.dir / "logs" / f"{name}.log").read_text().splitlines():
            if ln.startswith("DROPS "):
                return json.loads(ln.split(" ", 2)[2])
        raise AssertionError(f"{name} printed no DROPS line")


class _Probe:
    """A plain subscriber to the whole team tree (and its tokens), as an observer."""

    def __init__(self, session, ring: Keyring | None = None):
        self.ring = ring  # an observer's keys: tell the team's own samples from forgeries
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self.tokens: list[str] = []
        self.lock = threading.Lock()
        session.declare_subscriber(keys.team_all(TEAM), self._on)
        session.liveliness().declare_subscriber(keys.all_alive(TEAM),
                                                lambda s: self.tokens.append(str(s.key_expr)),
                                                history=True)

    def _on(self, s) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with self.lock:
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), att))

    def of(self, key: str) -> list[tuple[bytes, bytes | None]]:
        with self.lock:
            return [(p, a) for k, p, a in self.samples if k == key]

    def saw(self, key: str, payload: bytes) -> bool:
        return any(p == payload for p, _ in self.of(key))

    def last_stage(self) -> Stage:
        """The newest stage the coordinator really sent."""
        k = keys.stage(TEAM)
        real = [p for p, a in self.of(k)
                if a is not None and self.ring.check_raw(k, p, a, "coordinator")]
        return decode(real[-1], Stage)

    def true_visited(self, goal, entered: set[str]) -> set[str]:
        """Goal sectors worldsim's (authentic) poses have shown a robot in, and those it
        said (`entered`) robots were in before the probe's links were up (its first
        poses can come a second or more after the run's first stage)."""
        out = set(entered)
        for k, p, a in list(self.samples):
            if k.endswith("/pose") and a is not None and self.ring.check_raw(k, p, a, "worldsim"):
                out.add(decode(p, Pose).vertex)
        return out & set(goal)


def _recorded(tmp: Path) -> list[tuple[str, bytes, bytes | None]]:
    """A whole earlier run of the same team (tiny), recorded with attachments: its stages,
    end and events, to be replayed into the next run."""
    run = _Run(tmp, "tiny", "earlier")
    with open_session(ZenohArgs(team=TEAM, connect=tuple(_wait_endpoints(run)))) as s:
        probe = _Probe(s)
        assert run.finish() == 0, run.lines[-10:]
    want = (keys.stage(TEAM), keys.end(TEAM), keys.event(TEAM, 1), keys.event(TEAM, 2))
    got = [(k, p, a) for k, p, a in probe.samples if k in want]
    assert sum(k == keys.end(TEAM) for k, _, _ in got) == 1 and len(got) >= 4, got
    return got


def _wait_endpoints(run: _Run) -> list[str]:
    deadline = time.monotonic() + 30
    while len(eps := _endpoints(run.proc.pid)) < 2:
        assert time.monotonic() < deadline, "no worldsim/coordinator endpoints"
        time.sleep(0.02)
    return eps


def _outsider(probe: _Probe, world_goal) -> tuple[list[tuple[str, bytes]], dict]:
    """Unsigned forgeries; (key, payload) list and the stage they aim at."""
    cur = probe.last_stage()
    si = StageInput.decode(cur.input)
    e, n = cur.epoch, cur.stage
    visited = set(si.visited)
    unvisited = [g for g in world_goal if g not in visited][:6]
    forged = [(keys.end(TEAM), encode(End("coordinator", e, n, "complete", tuple(world_goal), ())))]
    hi = dataclasses.replace(si, epoch=e + 50, stage=1)
    forged.append((keys.stage(TEAM), encode(Stage("coordinator", e + 50, 1, "start", hi.encode()))))
    forged += [(keys.event(TEAM, 1), encode(Event("1", 1, e, n, "done", v, 0, 0)))
               for v in unvisited]
    v2 = next(m.vertex for m in si.members if m.robot == 2)
    forged += [(keys.event(TEAM, 2), encode(Event("2", 2, e, n, "failed", v2, 0, 0,
                                                  "door closed", d)))
               for d in ("d9-10", "d10-11", "d11-12")]
    forged.append((keys.control(TEAM, "pause"), encode(Control("attacker", "pause"))))
    return forged, {"unvisited": unvisited}


def test_forgeries_against_the_default_run_are_dropped_and_counted(tmp_path):
    earlier = _recorded(tmp_path)
    run = _Run(tmp_path, "paper-office", "run")
    try:
        eps = _wait_endpoints(run)
        with open_session(ZenohArgs(team=TEAM, connect=tuple(eps))) as obs, \
                open_session(ZenohArgs(team=TEAM, connect=tuple(eps))) as evil:
            probe = _Probe(obs, Keyring.load(run.dir / "keys" / "observer.key"))
            run.wait_line("STAGE", 60)
            time.sleep(1.0)  # the attacker's and the probe's links to every agent (gossip)
            goal = list(load_world("paper-office").goal)
            forged, info = _outsider(probe, goal)
            for k, p in forged:
                evil.put(k, p)
            # the recording of the earlier run, attachments and all
            for k, p, a in earlier:
                evil.put(k, p, attachment=a)
            # liveliness: no proof, a wrong proof, a worldsim and a coordinator without one
            toks = [evil.liveliness().declare_token(keys.alive(TEAM, "agent", 1)),
                    evil.liveliness().declare_token(keys.alive(TEAM, "agent", 2, "00-11-22")),
                    evil.liveliness().declare_token(keys.alive(TEAM, "worldsim", None, "ab-cd")),
                    evil.liveliness().declare_token(keys.alive(TEAM, "coordinator"))]
            # a faulty robot 1 with its own key, its own events naming sectors it is not in,
            # sent while an operator holds the world still (so the stage stays current)
            op = Keyring.load(run.dir / "keys" / "operator.key")
            me = Keyring.load(run.dir / "keys" / "agent-1.key")
            _control(obs, op, "pause")
            cur = _settled_stage(obs, probe)
            si = StageInput.decode(cur.input)
            here = next(m.vertex for m in si.members if m.robot == 1)
            claims = [g for g in goal if g != here][:6]
            own = [(keys.event(TEAM, 1), encode(Event("1", 1, cur.epoch, cur.stage, "done", v, 0, 0)))
                   for v in claims]
            for k, p in own:
                evil.put(k, p, attachment=me.tag(k, p, ("coordinator", "observer")))
            time.sleep(0.3)
            entered = _entered(obs, probe.ring)  # the world is paused: nothing changes
            _control(obs, op, "resume")
            rc = run.finish()
            for t in toks:
                t.undeclare()
            missed = [k for k, p in forged + own + [(k, p) for k, p, _ in earlier]
                      if not probe.saw(k, p)]
            tokens_seen = set(probe.tokens)
            true_visited = probe.true_visited(goal, entered)
    finally:
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGKILL)
    summary = json.loads((run.dir / "summary.json").read_text())
    n_rec = {kind: sum(k == key for k, _, _ in earlier) for kind, key in
             (("stage", keys.stage(TEAM)), ("end", keys.end(TEAM)))}
    n_rec["event"] = sum("/event" in k for k, _, _ in earlier)
    co = summary["drops"]
    ws = run.drops("worldsim")
    agents = {r: run.drops(f"agent-{r}") for r in (1, 2, 3)}
    print(f"\nforged {len(forged)} + replayed {len(earlier)} + own {len(own)}; probe missed "
          f"{missed}\ncoordinator drops {co}\nworldsim drops {ws}\nagents {agents}\n"
          f"visited {summary['visited']} (poses: {sorted(true_visited)})")
    assert rc == 0, run.lines[-20:]
    assert missed == [] and {keys.alive(TEAM, "agent", 1)} <= tokens_seen
    assert summary["status"] == "complete" and set(summary["visited"]) == true_visited == set(goal)
    assert co.get("auth:event", 0) == len(info["unvisited"]) + 3 + n_rec["event"]
    assert co.get("alive_forged", 0) == 3
    assert co.get("event_vertex_mismatch", 0) == len(own)
    assert ws.get("end:auth", 0) == 1 + n_rec["end"]
    assert ws.get("control:auth", 0) == 1
    assert ws.get("alive:forged", 0) == 2
    for r, d in agents.items():
        assert d.get("auth:end", 0) == 1 + n_rec["end"], (r, d)
        assert d.get("auth:stage", 0) == 1 + n_rec["stage"], (r, d)
        assert d.get("alive:forged", 0) == 1, (r, d)  # the coordinator's token


def _settled_stage(session, probe: _Probe, quiet: float = 0.6, timeout: float = 20.0) -> Stage:
    """The coordinator's current stage once it has stayed the same for `quiet` s (the
    world is paused: nothing new can happen), as its state queryable says."""
    import msgpack

    deadline = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        got = [msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
               for r in session.get(keys.state(TEAM), timeout=2.0) if r.ok is not None]
        sid = (got[0]["epoch"], got[0]["stage"]) if got else None
        if sid != last:
            last, since = sid, time.monotonic()
        elif sid is not None and time.monotonic() - since >= quiet:
            m = probe.last_stage()
            assert (m.epoch, m.stage) == sid, ((m.epoch, m.stage), sid)
            return m
        time.sleep(0.1)
    raise AssertionError("the stage did not settle while the world was paused")


def _entered(session, ring: Keyring) -> set[str]:
    """The sectors worldsim has seen robots in, from its (authenticated) state reply."""
    import msgpack

    k = keys.world_state(TEAM)
    for r in session.get(k, timeout=5.0):
        if r.ok is not None and r.ok.attachment is not None and ring.check_raw(
                k, r.ok.payload.to_bytes(), r.ok.attachment.to_bytes(), "worldsim"):
            return set(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)["entered"])
    raise AssertionError("no authentic world state reply")


def _control(session, ring: Keyring, verb: str) -> None:
    k = keys.control(TEAM, verb)
    p = encode(Control("operator", verb))
    session.put(k, p, attachment=ring.tag(k, p, ("worldsim",)))
