"""Peak memory of a whole team run: every process's VmHWM, by role, and the wall time.

Runs `nashteam run WORLD` (real worldsim, coordinator and one agent per robot) and polls
/proc for the launcher's descendants every 0.2 s, keeping each process's last VmHWM
(the kernel's own peak of its resident set, so polling misses nothing but the last
0.2 s of a process's life) and its CPU time (utime + stime).

    python benchmarks/agent_memory.py [--rooms 20 --seed 3 --robots 8] [--planner game]
        [--timeout 300] [--world FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_TICK = os.sysconf("SC_CLK_TCK")
_NASHTEAM = str(Path(sys.executable).parent / "nashteam")


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            kids.setdefault(ppid, []).append(int(d))
    return kids


def _descendants(root: int) -> list[int]:
    kids, out, todo = _children(), [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(kids.get(p, []))
    return out


def _sample(pid: int) -> tuple[str, int, float] | None:
    """(role, VmHWM kB, CPU s) of a process, None if it is gone."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        status = Path(f"/proc/{pid}/status").read_text()
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    hwm = next((int(x.split()[1]) for x in status.splitlines() if x.startswith("VmHWM")), 0)
    args = [a.decode(errors="replace") for a in cmd]
    role = next((a for a in ("agent", "coordinator", "worldsim", "run") if a in args[1:4]),
                Path(args[0]).name if args else "?")
    if role == "agent" and "--id" in args:
        role = f"agent-{args[args.index('--id') + 1]}"
    return role, hwm, (int(stat[11]) + int(stat[12])) / _TICK


def measure(world: str, planner: str, timeout: float) -> tuple[dict, float, int, str]:
    """(pid -> (role, peak kB, CPU s), wall s, exit code, last output line)."""
    rd = tempfile.mkdtemp(prefix="agent-mem-")
    cmd = [_NASHTEAM, "run", world, "--planner", planner,
           "--timeout", str(timeout), "--run-dir", rd, "--no-report", "--no-record"]
    t0 = time.monotonic()
    log = open(Path(rd) / "launcher.log", "w+")
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    seen: dict[int, tuple[str, int, float]] = {}
    while p.poll() is None:
        for pid in _descendants(p.pid)[1:]:
            s = _sample(pid)
            if s is not None and s[1]:  # an exiting process has no cmdline nor VmHWM left
                seen[pid] = s
        time.sleep(0.2)
    wall = time.monotonic() - t0
    log.seek(0)
    lines = [x for x in log.read().splitlines() if x.strip()]
    return seen, wall, p.returncode, (lines[-1] if lines else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", help="a world file (else one is generated)")
    ap.add_argument("--rooms", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--planner", default="game")
    ap.add_argument("--timeout", type=float, default=300)
    a = ap.parse_args()
    world = a.world
    if world is None:
        world = tempfile.mktemp(suffix=".json", prefix="agent-mem-world-")
        subprocess.run([_NASHTEAM, "worldgen", "--rooms", str(a.rooms),
                        "--seed", str(a.seed), "--robots", str(a.robots), "-o", world],
                       check=True)
    seen, wall, rc, last = measure(world, a.planner, a.timeout)
    agents = sorted((v for v in seen.values() if v[0].startswith("agent-")),
                    key=lambda v: int(v[0].split("-")[1]))
    print(f"world {world}, planner {a.planner}: exit {rc}, wall {wall:.1f} s; {last}")
    print(f"load average {Path('/proc/loadavg').read_text().strip()}")
    print("| process | VmHWM MiB | CPU s |\n|---|---|---|")
    for role, hwm, cpu in agents + sorted(v for v in seen.values() if not v[0].startswith("agent-")):
        print(f"| {role} | {hwm / 1024:.1f} | {cpu:.2f} |")
    if agents:
        h = [v[1] / 1024 for v in agents]
        print(f"agents: {len(h)}, VmHWM max {max(h):.1f} MiB, median {statistics.median(h):.1f}")


if __name__ == "__main__":
    main()
