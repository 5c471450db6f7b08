"""Stage latency: first-finisher event -> every agent holds its new action.

Starts the real coordinator and N real agent processes on loopback; this process plays
worldsim (liveliness token and poses, no physics) and the finisher: before every stage it
moves every robot to a new point of its start sector (a seeded sequence) and publishes
the poses, then publishes a `done` event for the current stage on behalf of one robot
(carrying that robot's new position) and waits until every agent's status for the next
stage has arrived (each status is published the moment its replica has planned the
stage, so arrival is an upper bound of "holds its new action"). So every stage input
differs (members' positions, hence energies and often the joint action); the visited set
stays the start sectors', so the run never ends. Next to it, in the same run, the plain
Zenoh put-to-callback latency between two processes. With `--router`, every measurement
is repeated with every process a client of one `nashteam router` (the several-machine
deployment) and printed next to its peer-to-peer row.

Every row gives its samples and its timeouts: a stage whose statuses did not all arrive
within 5 s counts as a timeout and is not in the percentiles (which are over the samples
only); `distinct plans` counts the different joint actions the agents reported.

    python benchmarks/stage_latency.py [--agents 3 10] [--stages 200] [--router]
"""

from __future__ import annotations

import argparse
import random
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from shared.wire import keys
from shared.wire.messages import DecodeError, Event, Pose, Stage, Status, decode, encode
from shared.core.quant import qpos
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.core.worldfile import load_world

_ECHO = r"""
import sys, time, zenoh, json
from shared.wire.transport import ZenohArgs, open_session
lat = []
z = (ZenohArgs(mode="client", connect=(sys.argv[1],)) if sys.argv[2:] == ["client"]
     else ZenohArgs(listen=(sys.argv[1],)))
with open_session(z) as s:
    def cb(sample):
        lat.append(time.monotonic_ns() - int(sample.payload.to_bytes()))
    s.declare_subscriber("bench/ping", cb)
    print("READY", flush=True)
    sys.stdin.readline()
print(json.dumps(lat), flush=True)
"""


PLAIN_N = 1000  # puts per plain-latency row


def _zenoh(router: str | None, listen: str | None = None) -> ZenohArgs:
    """This process's session: a client of `router`, else a peer (listening on `listen`)."""
    if router:
        return ZenohArgs(mode="client", connect=(router,))
    return ZenohArgs(listen=(listen,) if listen else ())


def _flags(router: str | None, listen: str, *connect: str) -> list[str]:
    """A child's Zenoh flags: a client of `router`, else a peer listening and connecting."""
    if router:
        return ["--mode", "client", "--connect", router]
    return ["--listen", listen, *(x for ep in connect for x in ("--connect", ep))]


def plain_latency(n: int = 1000, router: str | None = None) -> list[float]:
    """Put-to-callback latency (ms) between this process and a child, same clock
    (both clients of `router` when given)."""
    port = free_ports(1)[0]
    ep = router or f"tcp/127.0.0.1:{port}"
    child = subprocess.Popen([sys.executable, "-c", _ECHO, ep, "client" if router else "peer"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().startswith("READY")
        with open_session(ZenohArgs(mode="client", connect=(ep,)) if router
                          else ZenohArgs(connect=(ep,))) as s:
            pub = s.declare_publisher("bench/ping", express=True)
            time.sleep(0.3)
            for _ in range(n):
                pub.put(str(time.monotonic_ns()).encode())
                time.sleep(0.002)
            time.sleep(0.2)
        out, _ = child.communicate("\n", timeout=10)
        import json
        return [x / 1e6 for x in json.loads(out.strip().splitlines()[-1])]
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


@dataclass
class StageRun:
    """What one stage-latency row measured."""

    lat: list[float] = field(default_factory=list)  # event -> every agent's status, ms
    co_lat: list[float] = field(default_factory=list)  # event -> the stage itself, ms
    timeouts: int = 0  # stages whose statuses did not all arrive within 5 s
    co_timeouts: int = 0  # of those, stages that never arrived at all
    plans: set = field(default_factory=set)  # distinct joint actions reported


def stage_latency(world_name: str, n_agents: int, stages: int,
                  router: str | None = None, seed: int = 1) -> StageRun:
    """Event -> every agent's status of the new stage, and event -> the stage itself;
    every process a client of `router` when given, else peers."""
    world = load_world(world_name)
    robots = [r.id for r in world.robots[:n_agents]]
    ports = free_ports(2 + n_agents)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    out = StageRun()
    rng = random.Random(seed)
    with Supervisor() as sup:
        with open_session(_zenoh(router, ep[0])) as s:
            token = s.liveliness().declare_token(keys.alive("default", "worldsim"))
            got: dict[tuple[int, int], set[int]] = {}
            acts: dict[tuple[int, int], dict[int, str]] = {}
            cond = threading.Condition()
            current: list[tuple[int, int]] = [(0, 0)]

            def on_status(sample):
                try:
                    st = decode(sample.payload.to_bytes(), Status)
                except DecodeError:
                    return
                with cond:
                    got.setdefault((st.epoch, st.stage), set()).add(st.robot)
                    acts.setdefault((st.epoch, st.stage), {})[st.robot] = st.action
                    cond.notify_all()

            stage_seen: dict[tuple[int, int], float] = {}

            def on_stage(sample):
                now = time.perf_counter()
                try:
                    m = decode(sample.payload.to_bytes(), Stage)
                except DecodeError:
                    return
                with cond:
                    stage_seen.setdefault((m.epoch, m.stage), now)
                    current[0] = max(current[0], (m.epoch, m.stage))
                    cond.notify_all()

            s.declare_subscriber(keys.all_status("default"), on_status)
            s.declare_subscriber(keys.stage("default"), on_stage)
            pubs = {r: s.declare_publisher(keys.pose("default", r)) for r in robots}
            evs = {r: s.declare_publisher(keys.event("default", r), express=True) for r in robots}
            starts = {r.id: r for r in world.robots}
            pos = {r: (starts[r].position.x, starts[r].position.y) for r in robots}

            def move() -> None:
                """Every robot to a new point of its start sector, 0.4 m from its walls."""
                for r in robots:
                    sec = world.sector(starts[r].sector)
                    pos[r] = (round(rng.uniform(sec.xmin + 0.4, sec.xmax - 0.4), 3),
                              round(rng.uniform(sec.ymin + 0.4, sec.ymax - 0.4), 3))

            def poses(tick: int) -> None:
                for r in robots:
                    pubs[r].put(encode(Pose("worldsim", r, tick * 0.05, tick, pos[r][0],
                                            pos[r][1], 0.0, starts[r].sector)))

            co = sup.start("coordinator", python_cmd(
                "coordinator", "--world", world_name, "--robots", str(n_agents),
                *_flags(router, ep[1], ep[0]), "--log", f"/tmp/stage-bench-{ports[1]}.log"))
            co.wait_ready(30)
            for i, r in enumerate(robots):
                sup.start(f"agent-{r}", python_cmd("agent", "--id", str(r), "--world", world_name,
                                                    *_flags(router, ep[2 + i], ep[0], ep[1]),
                                                    "--quiet"))
            for r in robots:
                sup.get(f"agent-{r}").wait_ready(30)
            tick = 0
            deadline = time.monotonic() + 30
            while current[0] == (0, 0) and time.monotonic() < deadline:
                tick += 1
                poses(tick)
                time.sleep(0.05)
            for k in range(stages):
                with cond:
                    sid = current[0]
                    cond.wait_for(lambda: got.get(sid, set()) >= set(robots), timeout=5)
                r = robots[k % len(robots)]
                move()
                tick += 1
                poses(tick)
                t0 = time.perf_counter()
                evs[r].put(encode(Event(str(r), r, sid[0], sid[1], "done", starts[r].sector,
                                        qpos(pos[r][0]), qpos(pos[r][1]))))
                with cond:
                    ok = cond.wait_for(lambda: current[0] > sid and
                                       got.get(current[0], set()) >= set(robots), timeout=5)
                    staged = current[0] > sid
                if ok:
                    out.lat.append((time.perf_counter() - t0) * 1000.0)
                else:
                    out.timeouts += 1
                if staged:
                    out.co_lat.append((stage_seen[current[0]] - t0) * 1000.0)
                else:
                    out.co_timeouts += 1
            with cond:
                out.plans = {tuple(sorted(a.items())) for sid_, a in acts.items()
                             if set(a) >= set(robots)}
            token.undeclare()
    return out


def _generated(robots: int) -> str:
    """A generated office (about 100 vertices) with enough robots, as a temporary file."""
    import json
    import tempfile

    from shared.core.worldgen import generate, to_json

    f = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False)
    json.dump(to_json(generate(rooms=30, seed=1, robots=robots)), f)
    f.close()
    return f.name


def pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def _start_router(sup: Supervisor) -> str:
    """A `nashteam router` child on a free loopback port; its endpoint."""
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    sup.start("router", python_cmd("router", "--listen", ep, "--quiet")).wait_ready(30)
    return ep


def _row(path: str, n: int | str, xs: list[float], timeouts: int | str = "-",
         plans: int | str = "-", target: str = "-") -> str:
    if not xs:
        return f"| {path} | {n} | 0 | {timeouts} | {plans} | - | - | {target} |"
    return (f"| {path} | {n} | {len(xs)} | {timeouts} | {plans} | {statistics.median(xs):.3f} "
            f"| {pct(xs, 99):.3f} | {target} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--stages", type=int, default=200)
    ap.add_argument("--router", action="store_true",
                    help="also measure every path with all processes clients of a nashteam router")
    a = ap.parse_args()
    with Supervisor() as routers:
        router = _start_router(routers) if a.router else None
        modes = [("peer to peer", None)] + ([("clients via router", router)] if router else [])
        t_start = time.monotonic()
        print(f"{a.stages} stages per row; percentiles over the samples only")
        print("| path | agents | samples | timeouts | distinct plans | p50 ms | p99 ms | target |")
        print("|---|---|---|---|---|---|---|---|")
        for how, r in modes:
            xs = plain_latency(PLAIN_N, router=r)
            print(_row(f"plain Zenoh put -> callback ({how})", "-", xs,
                       f"{PLAIN_N - len(xs)} lost"), flush=True)
        for n in a.agents:
            world = "paper-office" if n <= 3 else _generated(n)
            label = "paper-office" if n <= 3 else "generated office, ~100 vertices"
            for how, r in modes:
                res = stage_latency(world, n, a.stages, router=r)
                print(_row(f"done event -> coordinator's stage received ({label}, {how})", n,
                           res.co_lat, res.co_timeouts))
                print(_row(f"done event -> all agents hold the new action ({label}, {how})", n,
                           res.lat, res.timeouts, len(res.plans),
                           "p50 < 2, p99 < 10 (10 agents)"), flush=True)
        print(f"run time {time.monotonic() - t_start:.0f} s")


if __name__ == "__main__":
    main()
