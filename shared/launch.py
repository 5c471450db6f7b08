"""`nashteam run WORLD`: the whole team as separate OS processes over Zenoh on loopback.

worldsim, the coordinator and one agent per robot are started as children (each in its
own process group, explicit 127.0.0.1 endpoints, multicast off), supervised until the
coordinator ends the run, and stopped SIGINT -> SIGTERM -> SIGKILL. Everything lands in
a run folder: each child's log, the stage log, the coordinator's summary and every
agent status seen on the wire (statuses.jsonl), a recording of every sample under
nashteam/<team>/** (run.rec, see shared.recording) and the reports made from them
(shared.report: operators.md/.csv, summary.md/.json-like report.json, trajectories.png).
At the end the operator table is printed in the paper's notation with the summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from contextlib import ExitStack
from datetime import datetime
from pathlib import Path

from shared import keys
from shared.messages import DecodeError, Status, decode
from shared.recording import Header, Recorder, Writer
from shared.supervise import Supervisor, free_ports, python_cmd
from shared.transport import ZenohArgs, open_session
from shared.worldfile import load_world

__all__ = ["configure", "run", "operator_table", "sequences"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", help="bundled world name or world file path")
    p.add_argument("--robots", type=int, default=None, metavar="N", help="the world's first N robots")
    p.add_argument("--seed", type=int, default=0, help="worldsim seed (doors, furniture)")
    p.add_argument("--rtf", type=float, default=None,
                   help="pace worldsim at this real-time factor instead of lockstep")
    p.add_argument("--team", default="default", help="team name (key prefix nashteam/<team>)")
    p.add_argument("--run-dir", default=None, help="run folder (default runs/<time>-<world>)")
    p.add_argument("--timeout", type=float, default=300.0, help="wall seconds before giving up")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run's Zenoh traffic into run.rec")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the reports (operators.md/.csv, summary.md, trajectories.png)")


def run(args: argparse.Namespace) -> int:
    from shared.errors import UsageError

    world = load_world(args.world)
    n = args.robots if args.robots is not None else len(world.robots)
    if not 1 <= n <= len(world.robots):
        raise UsageError(f"--robots {n}: the world has {len(world.robots)} robots")
    try:
        keys.check_id(args.team, "team")
    except ValueError as e:
        raise UsageError(f"--team: {e}") from None
    robots = [r.id for r in world.robots[:n]]
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or Path("runs") / f"{stamp}-{world.name}").resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    print(f"run folder: {run_dir}", flush=True)
    ports = free_ports(3 + n)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    world_arg = args.world
    team = ["--team", args.team]
    progress = _Progress(robots, quiet=args.quiet)
    t0 = time.monotonic()
    with Supervisor(log_dir=run_dir / "logs", on_line=progress.line) as sup:
        timing = ["--rtf", str(args.rtf)] if args.rtf is not None else ["--lockstep"]
        ws = sup.start("worldsim", python_cmd("worldsim", "--world", world_arg, "--seed",
                                               str(args.seed), "--robots", str(n), *timing,
                                               "--listen", ep[0], *team))
        ws.wait_ready(30)
        co = sup.start("coordinator", python_cmd(
            "coordinator", "--world", world_arg, "--robots", str(n), "--listen", ep[1],
            "--connect", ep[0], "--log", str(run_dir / "stages.log"),
            "--summary", str(run_dir / "summary.json"), *team))
        co.wait_ready(30)
        with open_session(ZenohArgs(team=args.team, listen=(ep[2],),
                                    connect=(ep[0], ep[1]))) as obs, \
                open(run_dir / "statuses.jsonl", "w", encoding="utf-8") as rec, \
                ExitStack() as stack:
            lock = threading.Lock()
            recorder = None
            if not args.no_record:
                writer = stack.enter_context(Writer(run_dir / "run.rec", Header(
                    team=args.team, keyexpr=keys.team_all(args.team), started_ns=time.time_ns(),
                    world=args.world, meta={"robots": robots, "seed": args.seed})))
                recorder = Recorder(obs, writer, keys.team_all(args.team), args.team,
                                    poll_s=0.5).start()
                stack.callback(recorder.close)

            def record(sample) -> None:
                try:
                    st = decode(sample.payload.to_bytes(), Status)
                except DecodeError:
                    return
                with lock:
                    rec.write(json.dumps({"robot": st.robot, "epoch": st.epoch, "stage": st.stage,
                                          "vertex": st.vertex, "action": st.action,
                                          "input": st.input_digest, "solution": st.solution_digest,
                                          "mode": st.mode, "distance": st.distance,
                                          "energy": st.energy, "plan_ms": st.plan_ms}) + "\n")

            obs.declare_subscriber(keys.all_status(args.team), record)
            for i, rid in enumerate(robots):
                sup.start(f"agent-{rid}", python_cmd(
                    "agent", "--id", str(rid), "--world", world_arg, "--listen", ep[3 + i],
                    "--connect", ep[0], "--connect", ep[1], *team))
            for rid in robots:
                sup.get(f"agent-{rid}").wait_ready(30)
            deadline = t0 + args.timeout
            ended = lambda: any(x.startswith("END") for x in co.lines)  # noqa: E731
            while co.alive() and time.monotonic() < deadline:
                # agents leave on their own once the run has ended; before that, any exit is news
                dead = [c.name for c in sup.children if c is not co and not c.alive()
                        and (c.proc.returncode != 0 or not ended())]
                if dead:
                    print(f"error: {', '.join(dead)} exited unexpectedly; see {run_dir / 'logs'}",
                          file=sys.stderr)
                    break
                time.sleep(0.05)
            else:
                if co.alive():
                    print(f"error: the run did not end within {args.timeout:.0f} s",
                          file=sys.stderr)
            time.sleep(0.2)  # last statuses (agents report their end) reach the recorder
        codes = sup.stop_all()
    wall = time.monotonic() - t0
    summary = _read_json(run_dir / "summary.json")
    seqs = sequences(run_dir / "statuses.jsonl", robots)
    print(operator_table(seqs, robots))
    print(_summary_text(summary, wall, codes, odometry(run_dir / "statuses.jsonl")))
    (run_dir / "operators.json").write_text(json.dumps({str(r): seqs[r] for r in robots}, indent=1))
    if not args.no_report:
        from shared.report import load_run_dir, write_reports

        try:
            written, notes = write_reports(load_run_dir(run_dir, world=world), run_dir)
            for note in notes:
                print(f"report: {note}", file=sys.stderr)
            print("reports: " + ", ".join(p.name for p in written), flush=True)
        except Exception as e:  # a report must never turn a good run into a failed one
            print(f"report: could not be written: {type(e).__name__}: {e}", file=sys.stderr)
    return {"complete": 0, "unreachable": 3}.get(summary.get("status"), 1)


def sequences(statuses: Path, robots: list[int]) -> dict[int, list[str]]:
    """Each robot's operators from the statuses recorded in a run folder's
    statuses.jsonl (`shared.report.sequences` on its lines)."""
    from shared.report import sequences as from_statuses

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
