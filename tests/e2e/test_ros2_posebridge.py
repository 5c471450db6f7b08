"""A team of "real" ROS 2 robots: no worldsim in the team, the pose bridge in its role.

The robots are `nashteam worldsim --ros2`, paced (--rtf 4: no team agent answers its
lockstep) and under another team name, so it is only the robots' ROS side: their
/robot<r>/scan, odom and cmd_vel on its router. The team (with keys) is the pose bridge
(worldsim's role and key file, reading each robot's odom), the coordinator and three
agents on ROS 2 bodies without the sim clock, as on real robots: wall-time scans, their
ticks from the LaserScans' stamps, the poses' from the Odometry's. Robot 3 is reached at
a second endpoint of the router, so the bridge holds two ROS sessions. The paper office
must be explored completely, with every event backed by the bridge's poses and every
replica's digests equal to the logged stages'; and again with the coordinator killed
and restarted mid-run, recovering from its stage log, the agents and the bridge's
world state.
"""

from __future__ import annotations

import json
import re
import signal
import threading
import uuid
from collections import defaultdict

import msgpack
import pytest

from shared.wire import keys
from shared.wire.auth import Keyring, TeamKeys, agent_role, write_key_files
from shared.wire.messages import Status
from shared.wire.stagelog import replay
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.tools.launch import status_sink

pytest.importorskip("rosbags")

ROBOTS = (1, 2, 3)
_EP = "tcp/127.0.0.1:{}"


def _statuses(session, ring: Keyring, team: str, into: dict, lock: threading.Lock) -> None:
    """Every authenticated agent status: (epoch, stage) -> robot -> (input, solution)."""
    def take(st: Status) -> None:
        if st.input_digest and st.mode == "run":
            with lock:
                into[(st.epoch, st.stage)][st.robot] = (st.input_digest, st.solution_digest)

    session.declare_subscriber(keys.all_status(team), status_sink(ring, take))


def _world_state(session, ring: Keyring, team: str) -> dict:
    for r in session.get(keys.world_state(team), timeout=5.0):
        if r.ok is not None and ring.check(r.ok, "worldsim"):
            return msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
    return {}


def _team_run(d, restart_after: int | None = None, lose_log: bool = False) -> dict:
    """One run; with `restart_after`, the coordinator is SIGKILLed once stage 1.<n> is out
    and started again on the same stage log (`lose_log`: on none, the log deleted)."""
    team = f"pb{uuid.uuid4().hex[:8]}"
    kdir = d / "keys"
    write_key_files(TeamKeys.fresh(team, ROBOTS), kdir)
    ros, ros3, sim, bridge, coord, *agents = (_EP.format(p) for p in free_ports(5 + len(ROBOTS)))
    # robot 3 is reached at another endpoint of the router, as at a router of its own: the
    # bridge opens a session for each
    router = {1: ros, 2: ros, 3: ros3}
    config = d / "bridge.json"
    config.write_text(json.dumps({str(r): {"namespace": f"/robot{r}", "connect": [router[r]]}
                                  for r in ROBOTS}))
    common = ["--team", team]
    coordinator = python_cmd(
        "coordinator", "--world", "paper-office", "--listen", coord, "--connect", bridge,
        "--log", str(d / "stages.log"), "--summary", str(d / "summary.json"), *common,
        "--key-file", str(kdir / "coordinator.key"))
    by_stage: dict = defaultdict(dict)
    lock = threading.Lock()
    with Supervisor(cwd=d, log_dir=d / "logs") as sup:
        sup.start("robots", python_cmd(
            "worldsim", "--world", "paper-office", "--robots", str(len(ROBOTS)), "--rtf", "4",
            "--ros2", "--ros-listen", ros, "--ros-listen", ros3, "--listen", sim,
            "--team", f"{team}-robots")).wait_ready(30)
        ready = sup.start("posebridge", python_cmd(
            "posebridge", "paper-office", "--config", str(config), "--listen", bridge,
            *common, "--key-file", str(kdir / "worldsim.key"))).wait_ready(30)
        co = sup.start("coordinator", coordinator)
        co.wait_ready(30)
        ring = Keyring.load(kdir / "observer.key")
        with open_session(ZenohArgs(team=team, connect=(bridge, coord))) as obs:
            _statuses(obs, ring, team, by_stage, lock)
            for r, ep in zip(ROBOTS, agents):
                sup.start(f"agent-{r}", python_cmd(
                    "agent", "--id", str(r), "--world", "paper-office", "--listen", ep,
                    "--connect", bridge, "--connect", coord, *common,
                    "--key-file", str(kdir / f"{agent_role(r)}.key"), "--body", "ros2",
                    "--ros-namespace", f"/robot{r}", "--ros-connect", router[r]))
            for r in ROBOTS:
                sup.get(f"agent-{r}").wait_ready(30)
            if restart_after is not None:
                co.wait_line(lambda s: s.startswith(f"STAGE 1.{restart_after} "), 120)
                co.signal(signal.SIGKILL)
                co.proc.wait(10)
                if lose_log:
                    (d / "stages.log").unlink()
                co = sup.start("coordinator.2", coordinator)
            end = co.wait_line(lambda s: s.startswith("END "), 240)
            world = _world_state(obs, ring, team)
        # the coordinator and the agents leave on their own once the run has ended; the
        # rest are stopped
        left = {c.name: c.proc.wait(30) for c in (co, *(sup.get(f"agent-{r}") for r in ROBOTS))}
        codes = {**sup.stop_all(), **left}
    with lock:
        seen = {k: dict(v) for k, v in by_stage.items()}
    logs = {p.stem: p.read_text() for p in (d / "logs").glob("*.log")}
    return dict(dir=d, end=end, codes=codes, world=world, statuses=seen, logs=logs, ready=ready,
                summary=json.loads((d / "summary.json").read_text()))


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    return _team_run(tmp_path_factory.mktemp("posebridge"))


def _drops(text: str) -> dict:
    (line,) = re.findall(r"^DROPS \S+ (\{.*\})$", text, re.M)
    return json.loads(line)


@pytest.mark.timeout(300)
def test_the_paper_office_is_explored_on_the_bridges_poses(bridged):
    s, d = bridged["summary"], bridged["summary"]["drops"]
    assert bridged["end"].startswith("END status=complete"), bridged["end"]
    assert s["status"] == "complete" and len(s["visited"]) == 12 and s["disagreements"] == []
    print(f"\n{bridged['end']}; simulated {s['sim_time']:.1f} s in {s['wall_time']:.1f} s; "
          f"coordinator drops {d}")
    # every event the stages came from was backed by the bridge's poses (a few may miss
    # on a loaded machine: a pose dropped on its way)
    assert d.get("event_no_evidence", 0) <= 2 and d.get("event_vertex_mismatch", 0) <= 2
    assert not [k for k in d if k.startswith(("auth", "pose_", "alive_forged"))]
    assert all(c == 0 for c in bridged["codes"].values()), bridged["codes"]


@pytest.mark.timeout(300)
def test_every_replica_agrees_with_the_logged_stage_digests(bridged):
    logged = {(r["epoch"], r["stage"]): r["digest"]
              for r in replay(bridged["dir"] / "stages.log").records if r.get("type") == "stage"}
    seen = bridged["statuses"]
    assert logged and set(seen) == set(logged)
    for sid, per_robot in seen.items():
        assert set(per_robot) == set(ROBOTS), sid
        assert {i for i, _ in per_robot.values()} == {logged[sid]}, sid
        assert len({sol for _, sol in per_robot.values()}) == 1, sid


@pytest.mark.timeout(300)
def test_the_bridge_dropped_nothing_and_its_world_state_shows_what_the_robots_entered(bridged):
    w, logs = bridged["world"], bridged["logs"]
    assert "ros_sessions=2" in bridged["ready"].split()
    assert _drops(logs["posebridge"]) == {}
    for r in ROBOTS:  # no ROS sample an agent could not read
        assert not [k for k in _drops(logs[f"agent-{r}"]) if k.startswith("ros:")]
    assert w["mode"] == "posebridge" and (w["epoch"], w["stage"]) == (0, 0)
    assert set(bridged["summary"]["visited"]) <= set(w["entered"])
    assert sorted(r["id"] for r in w["robots"]) == list(ROBOTS)
    assert all(r["vertex"] for r in w["robots"])


@pytest.mark.timeout(300)
def test_a_restarted_coordinator_recovers_from_the_bridges_world_state(tmp_path):
    run = _team_run(tmp_path, restart_after=3)
    s, logs = run["summary"], run["logs"]
    again = logs["coordinator.2"]
    print(f"\n{run['end']}; coordinator drops {s['drops']}")
    assert run["end"].startswith("END status=complete") and len(s["visited"]) == 12
    assert re.search(r"^RECOVER agents=\[[\d, ]+\] visited=\d+/12$", again, re.M), again
    assert re.search(r"^STAGE 2\.\d+ reason=restart ", again, re.M), again
    assert s["disagreements"] == [] and s["epoch"] == 2
    assert not [k for k in s["drops"] if k.startswith(("auth", "world_state", "visited_"))]
    assert {k: c for k, c in run["codes"].items() if k != "coordinator"} == dict.fromkeys(
        ["coordinator.2", "posebridge", "robots", "agent-1", "agent-2", "agent-3"], 0)


@pytest.mark.timeout(300)
def test_a_coordinator_that_lost_its_log_learns_the_teams_stage_from_the_agents(tmp_path):
    """The bridge sees no commands (its world state says stage 0.0), so only the agents
    can tell a coordinator without its log which stage the team holds: it asks them as
    they join, continues above it and completes (before: it restarted at 1.1, below every
    agent's stage, and the team stood still for ever)."""
    run = _team_run(tmp_path, restart_after=3, lose_log=True)
    s, again = run["summary"], run["logs"]["coordinator.2"]
    print(f"\n{run['end']}; coordinator drops {s['drops']}")
    assert re.search(r"^EPOCH 2: agent \d holds stage 1\.\d+, which the stage log does not "
                     r"have$", again, re.M), again
    assert re.search(r"^STAGE 2\.\d+ reason=restart ", again, re.M), again
    assert run["end"].startswith("END status=complete") and len(s["visited"]) == 12
    assert s["disagreements"] == [] and s["epoch"] == 2
