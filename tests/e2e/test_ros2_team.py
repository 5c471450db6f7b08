"""The paper scenario with every agent on a ROS 2 body against worldsim --ros2.

One `nashteam run paper-office --body ros2` (event-mode stages, lockstep on the sim
clock), checked several ways: Table 1's columns, digests agreeing at every stage and
with the native run's, the sensors and commands having gone over rmw_zenoh (the team's
recording holds no team Scan or Cmd), and nothing dropped as malformed.
"""

from __future__ import annotations

import json
import re
import subprocess
from collections import defaultdict

import pytest

from shared.wire import keys
from shared.wire.recording import iter_messages
from shared.wire.stagelog import replay
from shared.wire.supervise import python_cmd
from tests.table1 import COLUMNS

pytest.importorskip("rosbags")


@pytest.fixture(scope="module")
def ros_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros2run")
    rd = d / "run"
    out = subprocess.run(python_cmd("run", "paper-office", "--body", "ros2", "--run-dir", str(rd),
                                    "--timeout", "150", "--no-report"),
                         capture_output=True, text=True, timeout=220, cwd=d)
    return rd, out


@pytest.mark.timeout(240)
def test_the_paper_run_on_ros2_bodies_reproduces_table1(ros_run):
    rd, out = ros_run
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "Traceback" not in out.stdout + out.stderr
    summary = json.loads((rd / "summary.json").read_text())
    assert summary["status"] == "complete" and len(summary["visited"]) == 12
    assert summary["disagreements"] == []
    ops = json.loads((rd / "operators.json").read_text())
    assert {int(k): v for k, v in ops.items()} == COLUMNS


@pytest.mark.timeout(240)
def test_every_replica_agrees_with_the_logged_stage_digests(ros_run):
    rd, _ = ros_run
    logged = {(r["epoch"], r["stage"]): r["digest"] for r in replay(rd / "stages.log").records
              if r.get("type") == "stage"}
    by_stage: dict = defaultdict(dict)
    for line in (rd / "statuses.jsonl").read_text().splitlines():
        st = json.loads(line)
        if st["input"] and st["mode"] == "run":
            by_stage[(st["epoch"], st["stage"])][st["robot"]] = (st["input"], st["solution"])
    assert logged and set(by_stage) == set(logged)
    for sid, per_robot in by_stage.items():
        assert set(per_robot) == {1, 2, 3}, sid
        assert {d for d, _ in per_robot.values()} == {logged[sid]}, sid
        assert len({s for _, s in per_robot.values()}) == 1, sid


@pytest.mark.timeout(400)
def test_the_ros2_run_is_the_native_run(ros_run, paper_run):
    """Same stages, same digests: the ROS path changes the transport, not the run (the
    ranges' float32 and the yaw's quaternion round trip vanish in the quantised inputs)."""
    def digests(rd):
        return [r["digest"] for r in replay(rd / "stages.log").records if r.get("type") == "stage"]
    assert digests(ros_run[0]) == digests(paper_run)


@pytest.mark.timeout(240)
def test_scans_and_commands_went_over_ros2_and_nothing_was_malformed(ros_run):
    rd, out = ros_run
    _, msgs = iter_messages(rd / "run.mcap")
    seen = {m.metadata.get("key", "") for m in msgs}
    team = "default"
    assert {keys.pose(team, r) for r in (1, 2, 3)} <= seen  # the team's traffic is there
    assert not seen & {keys.scan(team, r) for r in (1, 2, 3)}
    assert not seen & {keys.cmd(team, r) for r in (1, 2, 3)}
    logs = "".join(p.read_text() for p in (rd / "logs").glob("*.log"))
    drops = [json.loads(x) for x in re.findall(r"^DROPS \S+ (\{.*\})$", logs, re.M)]
    assert len(drops) == 5  # worldsim, the coordinator, three agents
    assert not [k for d in drops for k in d if "malformed" in k or k.startswith(("ros:", "ack:"))]
