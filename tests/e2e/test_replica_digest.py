"""Two planner replicas in separate OS processes agree bit for bit on the same stage input.

Each replica is `python -m shared.cli solve WORLD STAGE_FILE`; they must print the same
input digest, joint action and solution digest, for the initial stage and for mid-run
stages of an event-mode run, on the paper office, every bundled world and a generated
office, with the exact and the brute-force solver.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from shared.core.logsim import simulate
from shared.core.planners import Planner
from shared.core.stage import StageInput
from shared.core.world import World
from shared.core.worldfile import bundled_worlds, load_world
from shared.core.worldgen import generate, to_json
from tests.table1 import ROBOTS, ROWS

TIMEOUT = 60


def _solve(world: str, stage_file: Path, *extra: str) -> dict:
    res = subprocess.run([sys.executable, "-m", "shared.cli", "solve", world, str(stage_file), *extra],
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _two_replicas(world: str, stage_file: Path, *extra: str) -> tuple[dict, dict]:
    """Start two replica processes at once and collect both answers."""
    cmd = [sys.executable, "-m", "shared.cli", "solve", world, str(stage_file), *extra]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = []
    try:
        for p in procs:
            out, err = p.communicate(timeout=TIMEOUT)
            assert p.returncode == 0, err
            outs.append(json.loads(out))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=5)
    assert procs[0].pid != procs[1].pid
    return outs[0], outs[1]


def _mid_run_stages(world: World, picks: int = 3) -> list[StageInput]:
    """A few stages of an event-mode run, as the coordinator would broadcast them."""
    later = [rec.input for rec in simulate(world, "event").stages[1:]]
    return later[:: max(1, len(later) // picks)][:picks]


def _expected(world: World, stage: StageInput, solver: str = "exact") -> dict:
    plan = Planner(world, solver).plan(stage)
    return {"input_digest": stage.digest(), "solution_digest": plan.solution_digest,
            "actions": dict(zip((str(r) for r in plan.robots), plan.labels)),
            "status": plan.status, "stage": [stage.epoch, stage.stage]}


def _agree(a: dict, b: dict, want: dict) -> None:
    for k in ("input_digest", "solution_digest", "actions", "status", "stage"):
        assert a[k] == b[k] == want[k], k
    assert a["cost"] == b["cost"]


@pytest.mark.timeout(120)
def test_initial_stage_replicas_agree(tmp_path):
    world = load_world("paper-office")
    stage = StageInput.initial(world)
    f = tmp_path / "stage1.bin"
    f.write_bytes(stage.encode())
    a, b = _two_replicas("paper-office", f)
    _agree(a, b, _expected(world, stage))
    assert a["actions"] == {str(r): lab for r, lab in zip(ROBOTS, ROWS[0])}
    # the file written by --write is byte-identical to ours
    g = tmp_path / "written.bin"
    _solve("paper-office", f, "--write", str(g))
    assert g.read_bytes() == f.read_bytes()


@pytest.mark.timeout(180)
def test_mid_run_event_stages_replicas_agree(tmp_path):
    world = load_world("paper-office")
    stages = _mid_run_stages(world)
    assert len(stages) == 3 and len({s.digest() for s in stages}) == 3
    # mid-run stages put robots off the sector centres (where the event run stopped them)
    assert any(m.position != world.sector(m.vertex).centre
               for s in stages for m in s.members if m.vertex.startswith("s"))
    for s in stages:
        f = tmp_path / f"stage{s.stage}.bin"
        f.write_bytes(s.encode())
        a, b = _two_replicas("paper-office", f)
        _agree(a, b, _expected(world, s))


@pytest.mark.timeout(180)
@pytest.mark.parametrize("name", bundled_worlds())
def test_brute_and_exact_replicas_agree_on_every_bundled_world(tmp_path, name):
    world = load_world(name)
    for s in [StageInput.initial(world)] + _mid_run_stages(world, 2):
        if len(s.members) > 5:
            continue
        f = tmp_path / f"{name}-{s.stage}.bin"
        f.write_bytes(s.encode())
        exact = _solve(name, f, "--solver", "exact")
        brute = _solve(name, f, "--solver", "brute")
        _agree(exact, brute, _expected(world, s))


@pytest.mark.timeout(180)
def test_replicas_agree_on_a_generated_office_file(tmp_path):
    world = generate(10, 5, robots=3)
    wf = tmp_path / "office.json"
    wf.write_text(json.dumps(to_json(world)))
    stages = [StageInput.initial(world)] + _mid_run_stages(world, 2)
    for s in stages:
        f = tmp_path / f"gen-{s.stage}.bin"
        f.write_bytes(s.encode())
        a, b = _two_replicas(str(wf), f)
        _agree(a, b, _expected(world, s))
        brute = _solve(str(wf), f, "--solver", "brute")
        _agree(a, brute, _expected(world, s, "brute"))


def _other_world_stage(tmp_path: Path) -> Path:
    f = tmp_path / "other.bin"
    f.write_bytes(StageInput.initial(generate(4, 1, robots=2)).encode())
    return f


@pytest.mark.timeout(60)
def test_a_stage_for_another_world_is_refused_by_the_console_script(tmp_path):
    exe = Path(sys.executable).with_name("nashteam")
    if not exe.exists():
        pytest.skip("the nashteam console script is not installed next to this interpreter")
    res = subprocess.run([str(exe), "solve", "paper-office", str(_other_world_stage(tmp_path))],
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 2
    assert "world" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.timeout(60)
def test_a_stage_for_another_world_is_refused(tmp_path):
    res = subprocess.run([sys.executable, "-m", "shared.cli", "solve", "paper-office",
                          str(_other_world_stage(tmp_path))],
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 2
    assert "world" in res.stderr and "Traceback" not in res.stderr
