"""The paper scenario as separate processes over Zenoh on loopback."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

from shared.wire.stagelog import replay
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from tests.table1 import COLUMNS

ROOT = Path(__file__).resolve().parents[2]

TABLE1 = COLUMNS


def _statuses(run_dir: Path) -> list[dict]:
    return [json.loads(x) for x in (run_dir / "statuses.jsonl").read_text().splitlines()]


def _stage_digests(log: Path) -> dict[tuple[int, int], str]:
    return {(r["epoch"], r["stage"]): r["digest"] for r in replay(log).records
            if r.get("type") == "stage"}


@pytest.mark.timeout(180)
def test_paper_scenario_as_processes_reproduces_table1(tmp_path):
    run_dir = tmp_path / "run"
    t0 = time.monotonic()
    out = subprocess.run(python_cmd("run", "paper-office", "--run-dir", str(run_dir),
                                    "--timeout", "120"),
                         capture_output=True, text=True, timeout=170, cwd=tmp_path)
    wall = time.monotonic() - t0
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "Traceback" not in out.stdout + out.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert len(summary["visited"]) == 12
    assert summary["disagreements"] == []
    ops = json.loads((run_dir / "operators.json").read_text())
    assert {int(k): v for k, v in ops.items()} == TABLE1
    # every replica's digests agree at every stage and match the stage the coordinator logged
    logged = _stage_digests(run_dir / "stages.log")
    by_stage: dict[tuple[int, int], dict[int, tuple[str, str]]] = defaultdict(dict)
    for st in _statuses(run_dir):
        if st["input"] and st["mode"] == "run":
            by_stage[(st["epoch"], st["stage"])][st["robot"]] = (st["input"], st["solution"])
    assert set(by_stage) == set(logged)
    for sid, per_robot in by_stage.items():
        assert set(per_robot) == {1, 2, 3}, sid
        assert {d for d, _ in per_robot.values()} == {logged[sid]}, sid
        assert len({s for _, s in per_robot.values()}) == 1, sid
    # the distances printed are those in summary.json (the agents' last statuses)
    import re

    printed = {int(r): (float(d), float(e)) for r, d, e in re.findall(
        r"^robot (\d+): distance ([\d.]+) m, energy ([\d.]+)$", out.stdout, re.M)}
    assert set(printed) == {1, 2, 3}
    for r, (d, e) in printed.items():
        rec = summary["robots"][str(r)]
        assert (f"{rec['distance']:.2f}", f"{rec['energy']:.2f}") == (f"{d:.2f}", f"{e:.2f}"), r
    print(f"paper scenario: {len(logged)} stages, wall {wall:.1f} s")


@pytest.mark.timeout(180)
def test_processes_launched_one_by_one_through_deploy_scripts(tmp_path):
    """Agents, coordinator and worldsim started by hand in a shuffled order still team up."""
    ws_port, co_port, base = free_ports(3)
    env = {"NASHTEAM": str(Path(sys.executable).parent / "nashteam"),
           "WORLDSIM_PORT": str(ws_port), "COORD_PORT": str(co_port),
           "AGENT_PORT_BASE": str(base), "TEAM": "deploytest"}
    deploy = ROOT / "deploy"
    roles = [("worldsim", [str(deploy / "worldsim.sh"), "--robots", "3"]),
             ("coordinator", [str(deploy / "coordinator.sh"), "--robots", "3",
                              "--log", str(tmp_path / "stages.log"),
                              "--summary", str(tmp_path / "summary.json")])]
    roles += [(f"agent-{i}", [str(deploy / "agent.sh"), str(i), "--quiet"]) for i in (1, 2, 3)]
    random.Random(7).shuffle(roles)
    with Supervisor(env=env, cwd=tmp_path, log_dir=tmp_path / "logs") as sup:
        for name, cmd in roles:
            sup.start(name, cmd).wait_ready(30)
            time.sleep(0.3)
        co = sup.get("coordinator")
        co.wait_line(lambda s: s.startswith("END"), 150)
        assert co.proc.wait(timeout=10) == 0
        codes = sup.stop_all()
    assert all(c == 0 for c in codes.values()), codes
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert len(summary["visited"]) == 12
    assert summary["disagreements"] == []
    print("order:", [n for n, _ in roles])
