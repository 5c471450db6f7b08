"""Stage latency: first-finisher event -> every agent holds its new action.

Starts the real coordinator and N real agent processes on loopback; this process plays
worldsim (liveliness token and poses, no physics: robots stay at their starts) and the
finisher: it publishes a `done` event for the current stage on behalf of one robot and
waits until every agent's status for the next stage has arrived (each status is
published the moment its replica has planned the stage, so arrival is an upper bound of
"holds its new action"). Next to it, in the same run, the plain Zenoh put-to-callback
latency between two processes. With `--router`, every measurement is repeated with
every process a client of one `nashteam router` (the several-machine deployment) and
printed next to its peer-to-peer row. With `--auth`, every stage row is measured twice:
without keys and with every process authenticating (shared.wire.auth: the default of
`nashteam run`), so the rows show what the protection costs; the cost of one tag and one
check is printed too.

    python benchmarks/stage_latency.py [--agents 3 10] [--stages 200] [--router] [--auth]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import threading
import time

from shared.wire import keys
from shared.wire.auth import Keyring, TeamKeys, agent_role, write_key_files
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


def stage_latency(world_name: str, n_agents: int, stages: int,
                  router: str | None = None, auth: bool = False) -> tuple[list[float], list[float]]:
    """(event -> every agent's status of the new stage, event -> the stage itself), in ms;
    every process a client of `router` when given, else peers."""
    world = load_world(world_name)
    robots = [r.id for r in world.robots[:n_agents]]
    ports = free_ports(2 + n_agents)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    lat: list[float] = []
    co_lat: list[float] = []
    tk, kflag = _bench_keys(world, auth)
    ws_ring = tk.keyring("worldsim") if tk else Keyring.none()
    with Supervisor() as sup:
        with open_session(_zenoh(router, ep[0])) as s:
            bare = keys.alive("default", "worldsim")
            token = s.liveliness().declare_token(keys.alive(
                "default", "worldsim", None, ws_ring.token_proof(bare, ["coordinator"])))
            got: dict[tuple[int, int], set[int]] = {}
            cond = threading.Condition()
            current: list[tuple[int, int]] = [(0, 0)]

            def on_status(sample):
                try:
                    st = decode(sample.payload.to_bytes(), Status)
                except DecodeError:
                    return
                with cond:
                    got.setdefault((st.epoch, st.stage), set()).add(st.robot)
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

            def poses(tick: int) -> None:
                for r in robots:
                    st = starts[r]
                    msg = encode(Pose("worldsim", r, tick * 0.05, tick, st.position.x,
                                      st.position.y, 0.0, st.sector))
                    pubs[r].put(msg, attachment=ws_ring.tag(keys.pose("default", r), msg,
                                                            ["coordinator"]))

            co = sup.start("coordinator", python_cmd(
                "coordinator", "--world", world_name, "--robots", str(n_agents),
                *_flags(router, ep[1], ep[0]), "--log", f"/tmp/stage-bench-{ports[1]}.log",
                *kflag("coordinator")))
            co.wait_ready(30)
            for i, r in enumerate(robots):
                sup.start(f"agent-{r}", python_cmd("agent", "--id", str(r), "--world", world_name,
                                                    *_flags(router, ep[2 + i], ep[0], ep[1]),
                                                    "--quiet", *kflag(agent_role(r))))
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
                st = starts[r]
                t0 = time.perf_counter()
                msg = encode(Event(str(r), r, sid[0], sid[1], "done", st.sector,
                                   qpos(st.position.x), qpos(st.position.y)))
                ring = tk.keyring(agent_role(r)) if tk else Keyring.none()
                evs[r].put(msg, attachment=ring.tag(keys.event("default", r), msg,
                                                    ["coordinator"]))
                with cond:
                    ok = cond.wait_for(lambda: current[0] > sid and
                                       got.get(current[0], set()) >= set(robots), timeout=5)
                if ok:
                    lat.append((time.perf_counter() - t0) * 1000.0)
                    co_lat.append((stage_seen[current[0]] - t0) * 1000.0)
            token.undeclare()
    return lat, co_lat


def _bench_keys(world, auth: bool):
    """(team keys, role -> --key-file flags) for an authenticated run, else (None, no flags)."""
    if not auth:
        return None, lambda role: []
    import tempfile
    from pathlib import Path

    tk = TeamKeys.fresh("default", [r.id for r in world.robots])
    d = Path(tempfile.mkdtemp(prefix="stage-bench-keys-"))
    write_key_files(tk, d)
    return tk, lambda role: ["--key-file", str(d / f"{role}.key")]


def tag_cost(n: int = 20000) -> tuple[float, float]:
    """(µs to tag a stage-sized sample for 11 readers, µs to check one tag)."""
    tk = TeamKeys.fresh("default", range(1, 11))
    co, ag = tk.keyring("coordinator"), tk.keyring("agent-1")
    payload, key = bytes(600), "nashteam/default/stage"
    readers = [agent_role(r) for r in range(1, 11)] + ["observer"]
    t0 = time.perf_counter()
    for _ in range(n):
        att = co.tag(key, payload, readers)
    t1 = time.perf_counter()
    for _ in range(n):
        ag.check_raw(key, payload, att, "coordinator")
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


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


def _row(path: str, n: int | str, xs: list[float], target: str = "-") -> str:
    if not xs:
        return f"| {path} | {n} | 0 | - | - | {target} |"
    return (f"| {path} | {n} | {len(xs)} | {statistics.median(xs):.3f} | {pct(xs, 99):.3f} "
            f"| {target} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--stages", type=int, default=200)
    ap.add_argument("--router", action="store_true",
                    help="also measure every path with all processes clients of a nashteam router")
    ap.add_argument("--auth", action="store_true",
                    help="also measure every stage path with every process authenticating")
    a = ap.parse_args()
    if a.auth:
        tag_us, check_us = tag_cost()
        print(f"auth: tagging a 600-byte stage for 11 readers {tag_us:.1f} µs, "
              f"checking one tag {check_us:.1f} µs", flush=True)
    with Supervisor() as routers:
        router = _start_router(routers) if a.router else None
        modes = [("peer to peer", None)] + ([("clients via router", router)] if router else [])
        print("| path | agents | samples | p50 ms | p99 ms | target |")
        print("|---|---|---|---|---|---|")
        for how, r in modes:
            print(_row(f"plain Zenoh put -> callback ({how})", "-", plain_latency(router=r)),
                  flush=True)
        for n in a.agents:
            world = "paper-office" if n <= 3 else _generated(n)
            label = "paper-office" if n <= 3 else "generated office, ~100 vertices"
            for how, r in modes:
                for auth in ((False, True) if a.auth else (False,)):
                    lat, co_lat = stage_latency(world, n, a.stages, router=r, auth=auth)
                    how_ = how + (", authenticated" if auth else "")
                    print(_row(f"done event -> coordinator's stage received ({label}, {how_})",
                               n, co_lat))
                    print(_row(f"done event -> all agents hold the new action ({label}, {how_})",
                               n, lat, "p50 < 2, p99 < 10 (10 agents)"), flush=True)


if __name__ == "__main__":
    main()
