"""`nashteam run` records and reports; a recording replays to the same reports."""

from __future__ import annotations

import json
import re
import subprocess

import pytest

from shared.tools.report import comparable, load_recording
from shared.wire.recording import counts
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.core.worldfile import load_world
from tests.table1 import COLUMNS, ROWS

TABLE1 = {str(r): ops for r, ops in COLUMNS.items()}


@pytest.fixture(scope="module")
def run_dir(paper_run):
    return paper_run


@pytest.mark.timeout(260)
def test_run_writes_recording_and_reports(run_dir):
    for name in ("run.mcap", "operators.md", "operators.csv", "summary.md", "report.json",
                 "trajectories.png", "scene.png"):
        assert (run_dir / name).stat().st_size > 0, name
    rep = json.loads((run_dir / "report.json").read_text())
    assert rep["operators"] == TABLE1
    assert rep["status"] == "complete" and rep["visited"] == rep["goal"] == 12
    assert rep["stages"] == json.loads((run_dir / "summary.json").read_text())["stages"]
    assert rep["digest_disagreements"] == []
    md = (run_dir / "operators.md").read_text()
    assert "| 2 | " + " | ".join(ROWS[1]) + " |" in md
    assert (run_dir / "trajectories.png").read_bytes()[:4] == b"\x89PNG"
    assert (run_dir / "scene.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.timeout(260)
def test_paths_cross_the_doors_the_table_names(run_dir):
    """Each robot's recorded vertex sequence passes its TraverseDoor doors, in order."""
    data = load_recording(run_dir / "run.mcap")
    world = load_world("paper-office")
    by_name = {d.name: d.id for d in world.doors}
    first = data.stages[0]["tick"]
    for r, ops in TABLE1.items():
        seen = [v for t, (_, _, _, v) in sorted(data.poses[int(r)].items()) if t >= first]
        path = [v for i, v in enumerate(seen) if i == 0 or seen[i - 1] != v]
        pos = 0
        for op in ops:
            m = re.fullmatch(r"TD\((.+),(S\d+)\)", op)
            if not m:
                continue
            door, sector = by_name[m.group(1)], m.group(2).lower()
            pos = path.index(door, pos)
            assert path[pos + 1] == sector, (r, op, path)


@pytest.mark.timeout(260)
def test_report_of_the_recording_equals_the_live_report(run_dir, tmp_path):
    out = subprocess.run(python_cmd("report", str(run_dir / "run.mcap"), "--out", str(tmp_path)),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    live = json.loads((run_dir / "report.json").read_text())
    rec = json.loads((tmp_path / "report.json").read_text())
    assert comparable(rec) == comparable(live)
    assert (tmp_path / "operators.md").read_text() == (run_dir / "operators.md").read_text()
    assert (tmp_path / "trajectories.png").exists()


@pytest.mark.timeout(300)
def test_a_replayed_recording_records_to_the_same_reports(run_dir, tmp_path):
    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    rerec = tmp_path / "replayed.mcap"
    with Supervisor(log_dir=tmp_path / "logs", cwd=tmp_path) as sup:
        rec = sup.start("record", python_cmd("record", str(rerec), "--until-end", "--poll", "0.3",
                                            "--listen", ep))
        rec.wait_ready(60)
        rp = sup.start("replay", python_cmd("replay", str(run_dir / "run.mcap"), "--connect", ep,
                                            "--rate", "2"))
        assert rp.proc.wait(timeout=180) == 0
        assert rec.proc.wait(timeout=60) == 0
        sup.stop_all()
    assert "not kept: 0" in rec.lines[-1]
    assert counts(rerec)["dropped_total"] == "0"
    out = subprocess.run(python_cmd("report", str(rerec), "--out", str(tmp_path / "rep")),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    live = json.loads((run_dir / "report.json").read_text())
    again = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert comparable(again) == comparable(live)


@pytest.mark.timeout(120)
def test_a_truncated_recording_still_reports(run_dir, tmp_path):
    data = (run_dir / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 3])
    out = subprocess.run(python_cmd("report", str(cut), "--out", str(tmp_path / "rep")),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "truncated" in out.stdout
    bad = subprocess.run(python_cmd("report", str(tmp_path / "nope.mcap")),
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


@pytest.mark.timeout(240)
def test_inspect_and_view_work_on_a_replay(run_dir, tmp_path):
    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    gif = tmp_path / "view.gif"
    with Supervisor(log_dir=tmp_path / "logs", cwd=tmp_path) as sup:
        rp = sup.start("replay", python_cmd("replay", str(run_dir / "run.mcap"), "--listen", ep,
                                            "--wait", "1", "--hold", "30"))
        rp.wait_ready(60)
        view = subprocess.run(python_cmd("view", "--save", str(gif), "--duration", "4",
                                         "--connect", ep), capture_output=True, text=True,
                              timeout=120)
        assert view.returncode == 0, view.stderr
        snap = subprocess.run(python_cmd("inspect", "--json", "--connect", ep),
                              capture_output=True, text=True, timeout=60)
        assert snap.returncode == 0, snap.stderr
        sup.stop_all()
    from PIL import Image

    assert Image.open(gif).n_frames > 1
    d = json.loads(snap.stdout)
    assert d["coordinator"]["world"] == "paper-office"
    assert sorted(d["agents"]) == ["1", "2", "3"]
