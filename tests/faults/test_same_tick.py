"""Events of one tick (lockstep): worldsim says who holds the tick (`Held`), the
coordinator waits for all of them and forms the stage from the lowest robot id's,
learning from the others, so a run does not depend on which sample arrives first."""

from __future__ import annotations

import json
import subprocess

import pytest

from shared.wire.stagelog import replay
from shared.wire.supervise import python_cmd

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]


def _run(tmp, name: str) -> tuple[dict, list[str]]:
    d = tmp / name
    res = subprocess.run(python_cmd("run", "paper-office", "--planner", "route", "--run-dir",
                                    str(d), "--no-record", "--no-report", "--quiet",
                                    "--timeout", "120"),
                         capture_output=True, text=True, cwd=tmp, timeout=200)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    summary = json.loads((d / "summary.json").read_text())
    return summary, [r["digest"] for r in replay(d / "stages.log").records
                     if r.get("type") == "stage"]


def test_two_robots_events_of_one_tick_both_count_and_every_run_is_the_same(tmp_path):
    """The paper office under `route`: at stage 10 robot 1 sees a door closed and robot 2
    is done at the same tick. Before, the first to arrive formed the stage and the other
    was dropped as stale (the run then depended on the load: 1 run in 3 differed)."""
    (a, da), (b, db) = _run(tmp_path, "a"), _run(tmp_path, "b")
    for s in (a, b):
        assert s["status"] == "complete" and s["disagreements"] == []
        assert "event_stale" not in s["drops"] and "held_wait_over" not in s["drops"], s["drops"]
    assert da == db and len(da) == a["stages"]
