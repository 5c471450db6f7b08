"""Every process a client of one `nashteam router` on loopback: the paper scenario
completes, and two teams sharing the router do not hear each other.

The helpers here (router and team start-up, status recording) are shared by
test_secure.py and test_multihost.py.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import pytest

from shared.wire import keys
from shared.tools.launch import sequences
from shared.wire.messages import DecodeError, Stage, Status, decode
from shared.core.stage import StageInput
from shared.wire.supervise import Child, Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, file_enables_multicast, make_config, open_session
from tests.table1 import COLUMNS

TABLE1 = COLUMNS

Flags = Callable[[str], list[str]]  # role ("worldsim", "coordinator", "agent-<id>") -> flags


def start_router(sup: Supervisor, listen: str, *extra: str, name: str = "router",
                 wrap: list[str] | None = None) -> Child:
    """A router child, waited for until it is READY."""
    r = sup.start(name, (wrap or []) + python_cmd("router", "--listen", listen, *extra))
    r.wait_ready(60)
    return r


def client_flags(endpoint: str, *extra: str) -> Flags:
    """Every role a client of the router at `endpoint`."""
    return lambda role: ["--mode", "client", "--connect", endpoint, *extra]


def start_team(sup: Supervisor, tmp: Path, *, team: str, flags: Flags, world: str = "paper-office",
               robots: int = 3, prefix: str = "", wrap: Callable[[str], list[str]] | None = None,
               agent_ids: list[int] | None = None) -> Child:
    """worldsim (lockstep), the coordinator and one agent per robot; returns the coordinator.

    `wrap(role)` is put before each command (e.g. `ip netns exec NS`)."""
    wrap = wrap or (lambda role: [])
    ws = sup.start(f"{prefix}worldsim", wrap("worldsim") + python_cmd(
        "worldsim", "--world", world, "--robots", str(robots), "--lockstep", "--team", team,
        *flags("worldsim")))
    ws.wait_ready(60)
    co = sup.start(f"{prefix}coordinator", wrap("coordinator") + python_cmd(
        "coordinator", "--world", world, "--robots", str(robots), "--team", team,
        "--log", str(tmp / f"{team}.stagelog"), "--summary", str(tmp / f"{team}.summary.json"),
        *flags("coordinator")))
    co.wait_ready(60)
    ids = agent_ids or list(range(1, robots + 1))
    for i in ids:
        sup.start(f"{prefix}agent-{i}", wrap(f"agent-{i}") + python_cmd(
            "agent", "--id", str(i), "--world", world, "--team", team, "--quiet",
            *flags(f"agent-{i}")))
    for i in ids:
        sup.get(f"{prefix}agent-{i}").wait_ready(60)
    return co


def finish(co: Child, tmp: Path, team: str, timeout: float = 150) -> dict:
    """Wait for the coordinator's END and clean exit; its summary."""
    co.wait_line(lambda s: s.startswith("END"), timeout)
    assert co.proc.wait(timeout=30) == 0, co.lines[-20:]
    return json.loads((tmp / f"{team}.summary.json").read_text())


class StatusRecorder:
    """Records a team's agent statuses (the fields shared.tools.launch.sequences reads)."""

    def __init__(self, path: Path):
        self.path = path
        self._f = open(path, "w", encoding="utf-8")
        self._lock = threading.Lock()

    def __call__(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), Status)
        except DecodeError:
            return
        with self._lock:
            self._f.write(json.dumps({"robot": st.robot, "epoch": st.epoch, "stage": st.stage,
                                      "vertex": st.vertex, "action": st.action,
                                      "input": st.input_digest, "solution": st.solution_digest,
                                      "mode": st.mode}) + "\n")
            self._f.flush()

    def sequences(self, robots: list[int]) -> dict[int, list[str]]:
        with self._lock:
            self._f.flush()
        return sequences(self.path, robots)

    def close(self) -> None:
        with self._lock:
            self._f.close()


def assert_complete(summary: dict, goal: int | None = None) -> None:
    """A coordinator summary of a clean complete run: no digest disagreement, no
    liveliness token with an id outside the world (the summary holds a dict of them,
    id -> count, empty when there were none), every goal sector visited."""
    assert summary["status"] == "complete", summary
    assert summary["disagreements"] == []
    assert summary["ignored_ids"] == {}, summary["ignored_ids"]
    if goal is not None:
        assert len(summary["visited"]) == goal


def stop_clean(sup: Supervisor, expect_zero: Callable[[str], bool] = lambda name: True) -> dict:
    codes = sup.stop_all()
    bad = {n: c for n, c in codes.items() if expect_zero(n) and c != 0}
    assert not bad, (bad, {c.name: c.lines[-8:] for c in sup.children if c.name in bad})
    return codes


@pytest.mark.timeout(240)
def test_paper_scenario_through_a_router_while_a_second_team_shares_it(tmp_path):
    """Clients only; team `alpha` plays the paper office and reproduces Table 1 while team
    `beta` (robot ids 1 and 2 too) plays `tiny` through the same router; a third team's
    observer hears nothing and every stage arrives on its own team's key."""
    rport, = free_ports(1)
    ep = f"tcp/127.0.0.1:{rport}"
    with Supervisor(cwd=tmp_path, log_dir=tmp_path / "logs") as sup:
        router = start_router(sup, ep, "--lease-ms", "1000")
        assert "multicast=0" in router.lines[0]
        flags = client_flags(ep)
        with open_session(ZenohArgs(team="alpha", mode="client", connect=(ep,))) as obs:
            rec = StatusRecorder(tmp_path / "alpha-statuses.jsonl")
            obs.declare_subscriber(keys.all_status("alpha"), rec)
            gamma: list[str] = []
            obs.declare_subscriber(keys.team_all("gamma"), lambda s: gamma.append(str(s.key_expr)))
            obs.liveliness().declare_subscriber(keys.all_alive("gamma"),
                                                lambda s: gamma.append(str(s.key_expr)),
                                                history=True)
            stages: list[tuple[str, str]] = []

            def on_stage(sample) -> None:
                try:
                    m = decode(sample.payload.to_bytes(), Stage)
                    stages.append((str(sample.key_expr).split("/")[1],
                                   StageInput.decode(m.input).team))
                except (DecodeError, ValueError) as e:
                    stages.append((str(sample.key_expr), f"undecodable: {e}"))

            obs.declare_subscriber("nashteam/*/stage", on_stage)
            co_a = start_team(sup, tmp_path, team="alpha", flags=flags, prefix="alpha-")
            co_b = start_team(sup, tmp_path, team="beta", flags=flags, world="tiny", robots=2,
                              prefix="beta-")
            sa = finish(co_a, tmp_path, "alpha")
            sb = finish(co_b, tmp_path, "beta")
            time.sleep(0.3)  # the last statuses reach the recorder
            seqs = rec.sequences([1, 2, 3])
            rec.close()
        assert_complete(sa, goal=12)
        assert_complete(sb)
        assert set(sb["visited"]) >= set(sb["goal"])
        assert seqs == TABLE1
        assert gamma == []
        assert {k for k, _ in stages} == {"alpha", "beta"}
        assert all(k == t for k, t in stages), stages
        stop_clean(sup)
    # the router left on SIGINT with status 0, and logged its clients coming and going
    assert router.proc.returncode == 0
    assert any(x.startswith("LINK +") for x in router.lines)
    assert any(x.startswith("LINK -") for x in router.lines)


@pytest.mark.timeout(60)
def test_router_stops_on_sigterm_and_clients_without_it_fail_fast(tmp_path):
    rport, = free_ports(1)
    ep = f"tcp/127.0.0.1:{rport}"
    with Supervisor(cwd=tmp_path) as sup:
        # nothing listening yet: a client process says so and exits 2, no traceback
        co = sup.start("coordinator", python_cmd("coordinator", "--robots", "3", "--mode",
                                                 "client", "--connect", ep, "--log",
                                                 str(tmp_path / "x.stagelog")))
        assert co.proc.wait(timeout=60) == 2
        assert not any("Traceback" in x for x in co.lines), co.lines
        router = start_router(sup, ep)
        with open_session(ZenohArgs(mode="client", connect=(ep,))):
            router.wait_line(lambda s: s.startswith("LINK +"), 30)
        t0 = time.monotonic()
        router.signal(signal.SIGTERM)
        assert router.proc.wait(timeout=30) == 0
        print(f"router stopped in {time.monotonic() - t0:.2f} s")
        bad = sup.start("bad", python_cmd("router", "--config", str(tmp_path / "missing.json5")))
        assert bad.proc.wait(timeout=60) == 2
        assert any("cannot open the router" in x for x in bad.lines), bad.lines


@pytest.mark.timeout(200)
def test_host_scripts_through_a_router(tmp_path):
    """deploy/router.sh, host-sim.sh (worldsim + coordinator) and host-agents.sh (two agent
    'hosts') with ROUTER_EP: the run completes and every script exits 0."""
    root = Path(__file__).resolve().parents[2] / "deploy"
    rport, = free_ports(1)
    ep = f"tcp/127.0.0.1:{rport}"
    env = {"NASHTEAM": str(Path(sys.executable).parent / "nashteam"), "TEAM": "hosts",
           "ROUTER_EP": ep, "ROUTER_LISTEN": ep, "LEASE_MS": "1000", "ROBOTS": "3"}
    with Supervisor(env=env, cwd=tmp_path, log_dir=tmp_path / "logs") as sup:
        router = sup.start("router", [str(root / "router.sh")])
        assert "lease_ms=1000" in router.wait_ready(60)
        a1 = sup.start("host-a", [str(root / "host-agents.sh"), "1"])
        a23 = sup.start("host-b", [str(root / "host-agents.sh"), "2", "3"])
        for h, n in ((a1, 1), (a23, 2)):
            h.wait_line(lambda s, n=n: sum(x.startswith("READY agent") for x in h.lines) >= n, 60)
        sim = sup.start("host-sim", [str(root / "host-sim.sh"), "--log", "s.stagelog",
                                     "--summary", "s.json"])
        sim.wait_line(lambda s: s.startswith("END"), 150)
        assert sim.proc.wait(timeout=60) == 0, sim.lines[-10:]
        assert a1.proc.wait(timeout=60) == 0, a1.lines[-10:]
        assert a23.proc.wait(timeout=60) == 0, a23.lines[-10:]
        stop_clean(sup)
    assert_complete(json.loads((tmp_path / "s.json").read_text()), goal=12)


@pytest.mark.parametrize("name,mode", [("peer-loopback", "peer"), ("router", "router"),
                                       ("client", "client")])
def test_ready_configs_load_with_a_1_to_2_s_lease_and_no_multicast(name, mode):
    path = Path(__file__).resolve().parents[2] / "deploy" / "configs" / f"{name}.json5"
    c = make_config(ZenohArgs(mode="", config_file=str(path), lease_ms=0))
    assert json.loads(c.get_json("mode")) == mode
    assert 1000 <= json.loads(c.get_json("transport/link/tx/lease")) <= 2000
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False


def test_multicast_stays_off_unless_a_config_file_turns_it_on(tmp_path):
    silent, on = tmp_path / "silent.json5", tmp_path / "on.json5"
    silent.write_text('{ mode: "client", // multicast: { enabled: true }\n }')
    on.write_text('{ scouting: { multicast: { interface: "lo", enabled: true } } }')
    assert not file_enables_multicast(str(silent))
    assert file_enables_multicast(str(on))
    get = lambda p: json.loads(make_config(  # noqa: E731
        ZenohArgs(mode="", config_file=str(p))).get_json("scouting/multicast/enabled"))
    assert get(silent) is False and get(on) is True
