"""A whole team as separate OS processes over Zenoh on loopback (`nashteam run`).

worldsim, the coordinator and one agent per robot are started as children (each in its
own process group, explicit 127.0.0.1 endpoints, multicast off), supervised until the
coordinator ends the run, and stopped SIGINT -> SIGTERM -> SIGKILL. Everything lands in
a run folder: each child's log, the stage log, the coordinator's summary and every
agent status seen on the wire (statuses.jsonl), an MCAP recording of every sample under
nashteam/<team>/** with the Foxglove channels derived from them (run.mcap, see
shared.wire.recording and shared.tools.scene) and the reports made from them
(shared.tools.report: operators.md/.csv, summary.md/.json-like report.json, trajectories.png,
scene.png).
At the end the operator table is printed in the paper's notation with the summary.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from shared.wire import keys
from shared.wire.auth import Keyring, TeamKeys, agent_role, write_key_files
from shared.wire.messages import DecodeError, Status, decode
from shared.wire.recording import Header, Recorder, Writer
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.core.world import World

__all__ = ["TeamRun", "run_team", "operator_table", "sequences", "odometry"]


@dataclass(frozen=True, slots=True)
class TeamRun:
    """One `nashteam run`: what to start and where its results go."""

    world_arg: str  # as given: a bundled name or a path, passed on to the children
    world: World
    robots: tuple[int, ...]
    run_dir: Path
    team: str = "default"
    seed: int = 0
    rtf: float | None = None  # None: lockstep
    timeout: float = 300.0
    quiet: bool = False
    record: bool = True
    report: bool = True
    planner: str = "game"  # the stage inputs' planner field (shared.core.planners.canonical)
    body: str = "worldsim"  # "ros2": worldsim --ros2, every agent on a ROS 2 body (docs/ros2.md)
    start_wait: float | None = None  # the coordinator's --start-wait (None: its default)


_AGENTS_LEAVE_S = 5.0  # s the agents get to leave on their own after the run's end


class Interrupted(KeyboardInterrupt):
    """`nashteam run` got SIGINT, SIGTERM or SIGHUP: stop the children, then exit 130."""


@contextmanager
def _interrupts():
    """The first SIGINT/SIGTERM/SIGHUP raises Interrupted (the supervisor then stops every
    child by its ladder); any further one SIGKILLs every child's group at once, so the
    children are gone however impatient the user or the system is. (SIGKILL of the
    launcher itself is the children's parent watch's job: shared.wire.runtime.)"""
    holder: dict[str, Supervisor] = {}
    count = [0]

    def on_signal(signum, frame):
        count[0] += 1
        if count[0] == 1:
            raise Interrupted(signal.Signals(signum).name)
        sup = holder.get("sup")
        if sup is not None:
            sup.kill_all()

    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = {s: signal.signal(s, on_signal) for s in sigs}
    try:
        yield holder
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_team(cfg: TeamRun, on_line: Callable[[str, str], None] | None = None) -> int:
    """Start, supervise and stop the team; write the run folder. Exit 0 complete, 3
    unreachable, 1 otherwise. `on_line(child, line)` also sees every child's stdout line
    as it arrives (benchmarks time them)."""
    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    print(f"run folder: {cfg.run_dir}", flush=True)
    ep = [f"tcp/127.0.0.1:{p}" for p in free_ports(4 + len(cfg.robots))]  # last: ROS router
    # a fresh team secret and run id for every run: each child gets its own role's keys
    kdir = _key_files(cfg)
    progress = _Progress(list(cfg.robots), quiet=cfg.quiet)
    t0 = time.monotonic()
    def line(name: str, text: str) -> None:
        progress.line(name, text)
        if on_line is not None:
            on_line(name, text)

    with _interrupts() as held, \
            Supervisor(log_dir=cfg.run_dir / "logs", on_line=line) as sup:
        held["sup"] = sup
        co = _start_sim(sup, cfg, ep, kdir)
        with _observer(cfg, ep, Keyring.load(kdir / "observer.key")):
            for i, rid in enumerate(cfg.robots):
                sup.start(f"agent-{rid}", python_cmd(
                    "agent", "--id", str(rid), "--world", cfg.world_arg, "--listen", ep[3 + i],
                    "--connect", ep[0], "--connect", ep[1], "--team", cfg.team,
                    "--key-file", str(kdir / f"{agent_role(rid)}.key"), *_ros_agent(cfg, rid, ep)))
            lost = _wait_agents(sup, cfg)
            if len(lost) < len(cfg.robots):
                _supervise(sup, co, cfg, t0 + cfg.timeout, lost)
                if not co.alive():
                    _let_agents_leave(sup, _AGENTS_LEAVE_S)
            time.sleep(0.2)  # last statuses (agents report their end) reach the recorder
        codes = sup.stop_all()
    return _finish(cfg, time.monotonic() - t0, codes)


def _key_files(cfg: TeamRun) -> Path:
    """The run's key files, one per role (0600, in a 0700 folder of the run folder)."""
    kdir = cfg.run_dir / "keys"
    kdir.mkdir(mode=0o700, exist_ok=True)
    kdir.chmod(0o700)
    write_key_files(TeamKeys.fresh(cfg.team, [r.id for r in cfg.world.robots]), kdir)
    return kdir


def _start_sim(sup: Supervisor, cfg: TeamRun, ep: list[str], kdir: Path):
    n, team = str(len(cfg.robots)), ["--team", cfg.team]
    timing = ["--rtf", str(cfg.rtf)] if cfg.rtf is not None else ["--lockstep"]
    ros = ["--ros2", "--ros-listen", ep[-1]] if cfg.body == "ros2" else []
    sup.start("worldsim", python_cmd("worldsim", "--world", cfg.world_arg, "--seed",
                                     str(cfg.seed), "--robots", n, *timing, *ros,
                                     "--listen", ep[0], *team,
                                     "--key-file", str(kdir / "worldsim.key"))).wait_ready(30)
    co = sup.start("coordinator", python_cmd(
        "coordinator", "--world", cfg.world_arg, "--robots", n, "--listen", ep[1],
        "--connect", ep[0], "--log", str(cfg.run_dir / "stages.log"),
        "--summary", str(cfg.run_dir / "summary.json"), "--planner", cfg.planner, *team,
        *(["--start-wait", str(cfg.start_wait)] if cfg.start_wait is not None else []),
        "--key-file", str(kdir / "coordinator.key")))
    co.wait_ready(30)
    return co


def _ros_agent(cfg: TeamRun, rid: int, ep: list[str]) -> list[str]:
    """An agent's ROS 2 body flags: a client of worldsim's ROS router, its robot's
    namespace, paced by the sim clock (worldsim.ros2)."""
    if cfg.body != "ros2":
        return []
    return ["--body", "ros2", "--ros-namespace", f"/robot{rid}", "--ros-connect", ep[-1],
            "--sim-clock"]


@contextmanager
def _observer(cfg: TeamRun, ep: list[str], ring: Keyring):
    """The launcher's own session: statuses.jsonl (authenticated statuses only) and,
    unless turned off, run.mcap (every sample, as it came)."""
    with open_session(ZenohArgs(team=cfg.team, listen=(ep[2],), connect=(ep[0], ep[1]))) as obs, \
            open(cfg.run_dir / "statuses.jsonl", "w", encoding="utf-8") as out, \
            ExitStack() as stack:
        if cfg.record:
            _record(stack, obs, cfg)
        lock = threading.Lock()

        def write(st: Status) -> None:
            with lock:
                out.write(json.dumps({"robot": st.robot, "epoch": st.epoch, "stage": st.stage,
                                      "vertex": st.vertex, "action": st.action,
                                      "input": st.input_digest, "solution": st.solution_digest,
                                      "mode": st.mode, "distance": st.distance,
                                      "energy": st.energy, "plan_ms": st.plan_ms}) + "\n")

        obs.declare_subscriber(keys.all_status(cfg.team), status_sink(ring, write))
        yield obs


def status_sink(ring: Keyring, take: Callable[[Status], None]):
    """A subscriber callback that hands `take` every agent status that authenticates as
    its robot's and decodes (the rest is not the team's: left out)."""
    def on_status(sample) -> None:
        r = keys.parse_robot(str(sample.key_expr))
        if r is None or not ring.check(sample, agent_role(r)):
            return
        try:
            st = decode(sample.payload.to_bytes(), Status)
        except DecodeError:
            return
        take(st)

    return on_status


def _record(stack: ExitStack, obs, cfg: TeamRun) -> None:
    """run.mcap: every sample under the team's key expression and the derived channels."""
    from shared.tools.scene import Scene

    scene = Scene(cfg.team, world=cfg.world, world_name=cfg.world_arg)
    writer = stack.enter_context(Writer(cfg.run_dir / "run.mcap", Header(
        team=cfg.team, keyexpr=keys.team_all(cfg.team), started_ns=time.time_ns(),
        world=cfg.world_arg, meta={"robots": list(cfg.robots), "seed": cfg.seed}),
        derive=scene.take))
    recorder = Recorder(obs, writer, keys.team_all(cfg.team), cfg.team, poll_s=0.5).start()
    stack.callback(recorder.close)


def _let_agents_leave(sup: Supervisor, timeout: float) -> None:
    """Once the coordinator has ended the run every agent leaves on its own: give them
    the time to (stopping one in its teardown would show as a failed exit)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(
            c.alive() for c in sup.children if c.name.startswith("agent-")):
        time.sleep(0.05)


def _wait_agents(sup: Supervisor, cfg: TeamRun) -> set[str]:
    """Wait until every agent is up; the names of those that died while starting (a
    robot lost before the first stage: the coordinator starts without it after its start
    wait, docs/faults.md), each said once."""
    lost: set[str] = set()
    for rid in cfg.robots:
        name = f"agent-{rid}"
        try:
            sup.get(name).wait_ready(30)
        except RuntimeError:  # it exited before its ready line
            lost.add(name)
            print(f"warning: {name} exited ({sup.get(name).proc.returncode}) while starting; "
                  f"the team starts without it; see {cfg.run_dir / 'logs'}", file=sys.stderr)
        except TimeoutError:  # alive, not up (stopped, a crawling box): it may still come
            print(f"warning: {name} is not up after 30 s; the team starts without it and "
                  f"it joins if it comes; see {cfg.run_dir / 'logs'}", file=sys.stderr)
    if len(lost) == len(cfg.robots):
        print("error: every agent exited while starting", file=sys.stderr)
    return lost


def _supervise(sup: Supervisor, co, cfg: TeamRun, deadline: float, lost: set[str]) -> None:
    """Wait for the coordinator to end the run. An agent that dies before that is a fault
    the team absorbs (a robot lost: the coordinator restages without it, docs/faults.md):
    said once, and the run goes on. worldsim dying ends it (no world, no end)."""
    ended = lambda: any(x.startswith("END") for x in co.lines)  # noqa: E731
    while co.alive() and time.monotonic() < deadline:
        # agents leave on their own once the run has ended; before that, any exit is news
        dead = [c for c in sup.children if c is not co and not c.alive()
                and (c.proc.returncode != 0 or not ended())]
        for c in dead:
            if c.name.startswith("agent-") and c.name not in lost:
                lost.add(c.name)
                print(f"warning: {c.name} exited ({c.proc.returncode}) before the end; the team "
                      f"carries on without it; see {cfg.run_dir / 'logs'}", file=sys.stderr)
        if any(not c.name.startswith("agent-") for c in dead):
            gone = ", ".join(c.name for c in dead if not c.name.startswith("agent-"))
            print(f"error: {gone} exited unexpectedly; see {cfg.run_dir / 'logs'}",
                  file=sys.stderr)
            return
        if lost and len(lost) == len(cfg.robots):
            print("error: every agent exited before the end", file=sys.stderr)
            return
        time.sleep(0.05)
    if co.alive():
        print(f"error: the run did not end within {cfg.timeout:.0f} s", file=sys.stderr)


def _finish(cfg: TeamRun, wall: float, codes: dict[str, int]) -> int:
    run_dir, robots = cfg.run_dir, list(cfg.robots)
    odo = odometry(run_dir / "statuses.jsonl")
    summary = _final_odometry(run_dir / "summary.json", odo)
    seqs = sequences(run_dir / "statuses.jsonl", robots)
    print(operator_table(seqs, robots))
    print(_summary_text(summary, wall, codes, odo))
    (run_dir / "operators.json").write_text(json.dumps({str(r): seqs[r] for r in robots}, indent=1))
    if cfg.report:
        from shared.tools.report import load_run_dir, write_reports

        try:
            written, notes = write_reports(load_run_dir(run_dir, world=cfg.world), run_dir)
            for note in notes:
                print(f"report: {note}", file=sys.stderr)
            print("reports: " + ", ".join(p.name for p in written), flush=True)
        except Exception as e:  # a report must never turn a good run into a failed one
            print(f"report: could not be written: {type(e).__name__}: {e}", file=sys.stderr)
    return {"complete": 0, "unreachable": 3}.get(summary.get("status"), 1)


def sequences(statuses: Path, robots: list[int]) -> dict[int, list[str]]:
    """Each robot's operators from the statuses recorded in a run folder's
    statuses.jsonl (`shared.tools.report.sequences` on its lines)."""
    from shared.tools.report import sequences as from_statuses

    lines = statuses.read_text(encoding="utf-8").splitlines()
    return from_statuses([json.loads(x) for x in lines], robots)


def operator_table(seqs: dict[int, list[str]], robots: list[int]) -> str:
    head = ["k"] + [f"Robot {r}" for r in robots]
    depth = max((len(s) for s in seqs.values()), default=0)
    rows = [[str(k + 1)] + [seqs[r][k] if k < len(seqs[r]) else "" for r in robots]
            for k in range(depth)]
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*r) for r in rows])


def odometry(statuses: Path) -> dict[int, dict]:
    """Each robot's last reported distance and energy (running totals)."""
    out: dict[int, dict] = {}
    for line in statuses.read_text(encoding="utf-8").splitlines():
        d = json.loads(line)
        out[d["robot"]] = {"distance": d.get("distance", 0.0), "energy": d.get("energy", 0.0)}
    return out


def _summary_text(s: dict, wall: float, codes: dict[str, int], odo: dict[int, dict]) -> str:
    lines = [f"status: {s.get('status', 'unknown')}"
             + (f" (unreachable: {', '.join(s['unreachable'])})" if s.get("unreachable") else ""),
             f"stages: {s.get('stages', '?')}, simulated time {s.get('sim_time', 0.0):.1f} s, "
             f"wall time {wall:.1f} s"]
    for r, d in sorted(odo.items()):
        lines.append(f"robot {r}: distance {d.get('distance', 0.0):.2f} m, "
                     f"energy {d.get('energy', 0.0):.2f}")
    if s.get("disagreements"):
        lines.append(f"DIGEST DISAGREEMENTS: {len(s['disagreements'])}")
    bad = {k: v for k, v in codes.items() if v != 0}
    if bad:
        lines.append("exit codes: " + ", ".join(f"{k}={v}" for k, v in bad.items()))
    return "\n".join(lines)


def _final_odometry(path: Path, odo: dict[int, dict]) -> dict:
    """summary.json with each robot's distance and energy from its last status.

    The coordinator writes the summary when it ends the run, before the agents' final
    statuses (sent as they stop) arrive; the launcher prints those, so it puts them into
    the summary too: printed and written figures are the same."""
    summary = _read_json(path)
    robots = summary.get("robots")
    if not isinstance(robots, dict) or not odo:
        return summary
    for r, d in odo.items():
        robots.setdefault(str(r), {}).update(distance=d.get("distance", 0.0),
                                             energy=d.get("energy", 0.0))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(path)
    return summary


def _read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


class _Progress:
    """Turns children's STAGE/ACT/END lines into one progress line per stage."""

    def __init__(self, robots: list[int], quiet: bool):
        self.quiet = quiet
        self.actions = {r: "" for r in robots}
        self._lock = threading.Lock()

    def line(self, name: str, line: str) -> None:
        if self.quiet:
            return
        with self._lock:
            if name == "coordinator" and (line.startswith("STAGE") or line.startswith("END")):
                acts = "  ".join(f"{r}:{a or '-'}" for r, a in self.actions.items())
                print(f"{line}   [{acts}]", flush=True)
            elif line.startswith("ACT "):
                f = dict(x.split("=", 1) for x in line.split()[1:] if "=" in x)
                if f.get("robot", "").isdigit():
                    self.actions[int(f["robot"])] = f.get("action", "")
            elif "Traceback" in line or line.startswith("error"):
                print(f"[{name}] {line}", file=sys.stderr, flush=True)
