"""The report computations, without processes (the recording format: test_recording.py)."""

from __future__ import annotations

import json
import sys

import pytest

from shared.tools.report import (RunData, compute, operators_csv, operators_markdown, sequences,
                           write_reports)


def _status(robot, stage, action, inp="d", sol="s", **kw):
    return {"robot": robot, "epoch": 1, "stage": stage, "vertex": "", "action": action,
            "input": inp, "solution": sol, "mode": "run", "distance": kw.get("distance", 0.0),
            "energy": kw.get("energy", 0.0), "plan_ms": kw.get("plan_ms", 1.0)}


def _data() -> RunData:
    d = RunData(team="t", world_name="", robots=[1, 2])
    d.statuses = [_status(1, 0, "W()", inp=""), _status(1, 1, "FD(D3,4)"), _status(2, 1, "W()"),
                  _status(1, 2, "FD(D3,4)"), _status(2, 2, "GT(S2)"),
                  _status(1, 3, "TD(D3,4,S3)", distance=2.0, energy=3.0, plan_ms=5.0),
                  _status(2, 3, "GT(S2)", sol="other")]
    d.stages = [{"epoch": 1, "stage": k, "reason": "start" if k == 1 else "done", "tick": 10 * k,
                 "digest": "ab" * 32, "members": {1: ("s1", 0.0, 0.0), 2: ("s2", 5.0, 0.0)},
                 "visited": ["s1", "s2"], "goal": ["s1", "s2", "s3"], "beliefs": {}}
                for k in (1, 2, 3)]
    # robot 1 walks s1 -> d -> s3 -> s1 (redundant) ; robot 2 stays in s2 then enters s3 (redundant)
    d.poses = {1: {t: (t / 20, float(t), 0.0, v) for t, v in
                   ((10, "s1"), (11, "d1"), (12, "s3"), (13, "s1"))},
               2: {t: (t / 20, 5.0, float(t - 10), v) for t, v in
                   ((10, "s2"), (12, "s2"), (14, "s3"))}}
    return d


def test_sequences_count_a_carried_action_once():
    seqs = sequences(_data().statuses, [1, 2])
    assert seqs == {1: ["FD(D3,4)", "TD(D3,4,S3)"], 2: ["W()", "GT(S2)"]}


def test_compute_counts_entries_time_and_disagreements():
    rep = compute(_data())
    assert rep["stages"] == 3
    r1, r2 = rep["robots_summary"]["1"], rep["robots_summary"]["2"]
    assert (r1["sector_entries"], r1["redundant_entries"]) == (2, 1)  # s3 new, s1 again
    assert (r2["sector_entries"], r2["redundant_entries"]) == (1, 1)  # s3 after robot 1
    assert rep["redundant_entries"] == 2
    assert rep["sim_time"] == pytest.approx((12 - 10) / 20)  # goal covered when s3 entered
    assert r1["path_length"] == pytest.approx(2.0)
    assert (r1["distance"], r1["energy"], r1["plan_ms_max"]) == (2.0, 3.0, 5.0)
    assert rep["digest_disagreements"] == ["1:3"]


def test_operator_tables_in_paper_notation():
    rep = compute(_data())
    md = operators_markdown(rep).splitlines()
    assert md[0] == "| n | Robot 1 | Robot 2 |"
    assert md[2] == "| 1 | FD(D3,4) | W() |"
    assert md[3] == "| 2 | TD(D3,4,S3) | GT(S2) |"
    csv_lines = operators_csv(rep).splitlines()
    assert csv_lines[0] == "n,Robot 1,Robot 2"
    assert csv_lines[1] == '1,"FD(D3,4)",W()'


def test_reports_are_written_without_matplotlib(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails
    written, notes = write_reports(_data(), tmp_path)
    names = {p.name for p in written}
    assert {"operators.md", "operators.csv", "summary.md", "report.json"} <= names
    assert "trajectories.png" not in names
    assert any("matplotlib" in n for n in notes)
    assert "matplotlib" in (tmp_path / "summary.md").read_text()
    assert json.loads((tmp_path / "report.json").read_text())["stages"] == 3


def test_figure_is_drawn_with_a_world(tmp_path):
    pytest.importorskip("matplotlib")
    from shared.core.worldfile import load_world

    d = _data()
    d.world, d.world_name = load_world("paper-office"), "paper-office"
    written, notes = write_reports(d, tmp_path)
    png = tmp_path / "trajectories.png"
    assert png in written and png.read_bytes()[:4] == b"\x89PNG"
