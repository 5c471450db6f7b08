"""The logical simulator reproduces Table 1 of Skrzypczyk (2004) on the paper office.

Expected values are read from tests/data/table1.json (the reconstruction's `table1` and
`expected_trace`, row 6's typo fixed: robot 2 takes TD(D11,12,S12)), via tests/table1.py.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import subprocess
import sys

import pytest

from shared.core.game import StageGame
from shared.core.logsim import simulate
from shared.core.planners import Planner
from shared.core.quant import as_cost
from shared.core.stage import StageInput
from shared.core.worldfile import load_world
from tests.table1 import COLUMNS, COSTS, POSITIONS_BEFORE, ROWS, VERTICES_BEFORE, merge_waits

SOLVER_NAMES = ["exact", "brute"]


@pytest.fixture(scope="module")
def world():
    return load_world("paper-office")


def _names(world, vertex_ids):
    m = Planner(world).model()
    return [m.names[m.index[v]] for v in vertex_ids]


@pytest.mark.parametrize("solver", SOLVER_NAMES)
def test_sync_run_reproduces_table1_rows(world, solver):
    run = simulate(world, "sync", Planner(world, solver))
    assert run.status == "complete"
    assert [list(s.labels) for s in run.stages] == ROWS
    assert all(s.status == "ok" for s in run.stages)
    assert set(run.visited) == set(world.goal)


@pytest.mark.parametrize("solver", SOLVER_NAMES)
def test_sync_stage_costs_match_the_trace(world, solver):
    run = simulate(world, "sync", Planner(world, solver))
    assert [s.cost for s in run.stages] == pytest.approx(COSTS, abs=1e-3)


def test_sync_vertices_and_positions_before_each_stage_match_the_trace(world):
    run = simulate(world, "sync")
    assert [_names(world, s.vertices) for s in run.stages] == VERTICES_BEFORE
    for st, expected in zip(run.stages, POSITIONS_BEFORE, strict=True):
        for got, want in zip(st.positions, expected, strict=True):
            assert got == pytest.approx(want, abs=1e-3), (st.n, got, want)


@pytest.mark.parametrize("solver", SOLVER_NAMES)
def test_event_run_sequences_are_table1_columns(world, solver):
    run = simulate(world, "event", Planner(world, solver))
    assert run.status == "complete"
    assert run.sequences() == COLUMNS
    # the event reading re-plans more often than Table 1 has rows
    assert len(run.stages) > len(ROWS)


def test_merged_waits_helper_merges_only_consecutive_waits():
    assert merge_waits(["W()", "W()", "FD(x)", "W()"]) == ["W()", "FD(x)", "W()"]
    assert COLUMNS[1][-1] == "W()" and COLUMNS[1].count("W()") == 1
    assert COLUMNS[2][-1] == "W()" and len(COLUMNS[2]) == 7


@pytest.mark.parametrize("a", [0.3, 1.0, 10.0])
@pytest.mark.parametrize("R", [0.6, 5.0, 100.0])
def test_table1_is_robust_to_a_and_R(world, a, R):
    w = dataclasses.replace(world, params=dataclasses.replace(world.params, a=a, reward=R))
    run = simulate(w, "sync")
    assert [list(s.labels) for s in run.stages] == ROWS
    assert simulate(w, "event").sequences() == COLUMNS


def test_changed_parameters_change_the_costs(world):
    """The robustness test above really rebuilds the model (the cost moves with R)."""
    w = dataclasses.replace(world, params=dataclasses.replace(world.params, reward=100.0))
    costs = [s.cost for s in simulate(w, "sync").stages]
    assert costs[1] != pytest.approx(COSTS[1], abs=1.0)


def test_stage1_decision_margin_is_about_0_525(world):
    planner = Planner(world, "brute")
    _, game, _ = planner.game(StageInput.initial(world))
    assert isinstance(game, StageGame)
    costs = sorted(game.team_cost(p)
                   for p in itertools.product(*(range(len(o)) for o in game.options)))
    assert as_cost(costs[0]) == pytest.approx(COSTS[0], abs=1e-3)
    margin = as_cost(costs[1] - costs[0])
    assert margin == pytest.approx(0.525, abs=1e-3)
    # r times robot 3's S->D factor (S2 has no clutter, D1,2a is open): 0.5 * (1 + e^-3)
    m = planner.model()
    f = m.edges[(m.index["s2"], m.index["d1-2a"])].factor
    assert margin == pytest.approx(0.5 * f, abs=1e-6)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shared.cli", "plan", "paper-office", *args],
                          capture_output=True, text=True, timeout=60)


def test_cli_plan_prints_table1():
    res = _cli()
    assert res.returncode == 0, res.stderr
    rows = [ln.split() for ln in res.stdout.splitlines() if ln[:1].isdigit()]
    # the label "FD(D1,2 1)" contains a space: re-join its two halves
    joined = [[x for x in " ".join(r[1:]).replace("D1,2 1", "D1,2_1").split()] for r in rows]
    table = [[lab.replace("D1,2_1", "D1,2 1") for lab in r[:3]] for r in joined]
    assert [int(r[0]) for r in rows] == list(range(1, 8))
    assert table == ROWS
    assert "status: complete" in res.stdout


def test_cli_plan_json_parses_and_holds_table1():
    res = _cli("--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["status"] == "complete"
    assert [s["actions"] for s in doc["stages"]] == ROWS
    assert [s["cost"] for s in doc["stages"]] == pytest.approx(COSTS, abs=1e-3)


def test_cli_plan_event_mode_prints_the_sequences():
    res = _cli("--mode", "event", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["sequences"] == {str(k): v for k, v in COLUMNS.items()}
