"""`nashteam plan` against an independent derivation of the paper's game (tests/oracle.py),
stage by stage, on variants of the paper office the project was not tuned on
(tests/data/variants/: other starts, 2 and 4 robots, moved doors, other a / R / clutter /
door probabilities / door radius, robots starting together with a partial goal).

The oracle reads the world file itself and imports nothing of the project; the first
test checks that by reading its imports.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import pytest

from shared.cli import main
from tests import oracle
from tests.table1 import COSTS, ROWS

DATA = Path(__file__).resolve().parents[1] / "data"
VARIANTS = sorted((DATA / "variants").glob("*.json"))
ORACLE_ALLOWED = {"json", "math", "itertools", "numpy", "__future__"}
PAPER_OFFICE = Path(__file__).resolve().parents[2] / "shared" / "core" / "worlds" / "paper-office.json"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add("." if node.level else node.module.split(".")[0])
    return names


def _dynamic_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)
            and n.id in ("__import__", "importlib", "exec", "eval", "compile")}


def test_the_oracle_imports_nothing_of_the_project():
    path = Path(oracle.__file__)
    assert _imports(path) <= ORACLE_ALLOWED, _imports(path) - ORACLE_ALLOWED
    assert not _dynamic_imports(path)


def test_the_import_check_sees_a_project_import(tmp_path):
    """The check above fails on a file that imports the project (directly, relatively
    or dynamically)."""
    for src in ("from shared.core.model import Model\n", "import shared\n",
                "from . import table1\n", "m = __import__('shared')\n"):
        bad = tmp_path / "bad.py"
        bad.write_text("import math\n" + src)
        assert not (_imports(bad) <= ORACLE_ALLOWED and not _dynamic_imports(bad)), src


def test_the_oracle_derives_table1_from_the_equations():
    w = oracle.World(PAPER_OFFICE)
    stages, status = oracle.play(w, "sync")
    assert status == "complete"
    assert [s["actions"] for s in stages] == ROWS
    assert [s["cost"] for s in stages] == pytest.approx(COSTS, abs=1e-3)


def _plan(capsys, path: Path, mode: str, solver: str) -> tuple[int, dict]:
    code = main(["plan", str(path), "--json", "--mode", mode, "--solver", solver])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("solver", ["exact", "brute"])
@pytest.mark.parametrize("mode", ["sync", "event"])
@pytest.mark.parametrize("path", VARIANTS, ids=[p.stem for p in VARIANTS])
def test_every_stage_equals_the_independent_derivation(capsys, path, mode, solver):
    w = oracle.World(path)
    want, status = oracle.play(w, mode)
    code, got = _plan(capsys, path, mode, solver)
    assert status == "complete" and got["status"] == status and code == 0
    assert len(got["stages"]) == len(want)
    for g, o in zip(got["stages"], want):
        where = (path.stem, mode, solver, o["n"])
        assert g["vertices"] == o["vertices"], where
        # both quantise to micrometres; allow one micrometre of rounding difference
        assert [c for p in g["positions"] for c in p] == pytest.approx(
            [c for p in o["positions"] for c in p], abs=1.01e-6), where
        assert g["actions"] == o["actions"], where
        assert g["status"] == o["status"], where
        if o["cost"] is None:
            assert g["cost"] is None, where
        else:
            assert g["cost"] == pytest.approx(o["cost"], abs=1e-6), where
        assert g["finishers"] == o["finishers"], where
        assert g["visited"] == o["visited"], where
        # the free-move rule never changes a stage's minimum: the paper's literal action
        # sets give the same minimum of I
        assert o["paper_min"] == pytest.approx(o["game_min"], abs=1e-6), where


def _free_moves_played(w, stages) -> int:
    """Stages where some robot took a non-Wait action of zero length."""
    count = 0
    for s in stages:
        for v, p, lab in zip(s["vertices"], s["positions"], s["actions"]):
            vi = w.ids.index(v)
            act = next(a for a in w.actions(vi) if w.label(vi, a) == lab)
            if act[0] != "W" and w.energy(vi, act, p) == 0.0:
                count += 1
    return count


def test_the_variants_exercise_free_moves_stalls_and_shared_rewards():
    """The comparison above covers what the rule and the tie-breaks decide: free moves
    taken, stall-breaker stages, several robots entering one sector."""
    free = stalls = shared = 0
    for path in VARIANTS:
        w = oracle.World(path)
        for mode in ("sync", "event"):
            stages, _ = oracle.play(w, mode)
            free += _free_moves_played(w, stages)
            stalls += sum(1 for s in stages if s["status"] == "stall")
        verts = [r[1] for r in w.robots]
        shared += len(verts) != len(set(verts))
    assert free >= 5 and stalls >= 5 and shared >= 1, (free, stalls, shared)


def test_issue_13_cases_take_the_paper_s_free_moves(capsys):
    """Robots in S5, S10, S1: robot 1 plays GT(S5) from the S5/S6 wall at stage 2
    (I = -35.147, not a Wait at -32.709). Four robots in S4, S9, S2, S7: 6 sync stages."""
    _, doc = _plan(capsys, DATA / "variants" / "variant-starts-s5-s10-s1.json", "sync", "exact")
    st = doc["stages"][1]
    assert st["actions"][0] == "GT(S5)" and st["positions"][0] == [10.5, 1.0]
    assert st["cost"] == pytest.approx(-35.1471, abs=1e-4)
    _, doc = _plan(capsys, DATA / "variants" / "variant-four-robots.json", "sync", "exact")
    assert len(doc["stages"]) == 6 and doc["status"] == "complete"


def test_the_comparison_fails_when_the_model_departs_from_the_paper(monkeypatch, capsys):
    """Mutation check: with every free move left out again (the rule of 417d607) the
    project's stage 2 on the S5/S6 variant no longer equals the oracle's."""
    import functools

    from shared.core import game
    from shared.core.planners import replica

    class NoFreeMoves(game.StageGame):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            keep = [tuple(o for o in row if o.is_wait or o.energy > 0) for row in self.options]
            self.options = tuple(keep)
            self.cost_of = tuple(tuple(o.cost for o in row) for row in keep)
            self.wait_of = tuple(tuple(int(o.is_wait) for o in row) for row in keep)
            self.claim_of = tuple(tuple(o.claim for o in row) for row in keep)

    monkeypatch.setattr(replica, "StageGame", functools.partial(NoFreeMoves))
    path = DATA / "variants" / "variant-starts-s5-s10-s1.json"
    _, got = _plan(capsys, path, "sync", "exact")
    want, _ = oracle.play(oracle.World(path), "sync")
    assert got["stages"][1]["actions"] != want[1]["actions"]
    assert not math.isclose(got["stages"][1]["cost"], want[1]["cost"], abs_tol=1e-6)
