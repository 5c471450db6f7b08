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

With `--auth`, every stage row is measured twice: without keys and with every
process authenticating (shared.wire.auth, the default of `nashteam run`): the coordinator
and the agents get their role's `--key-file`, this process tags its poses and token as
worldsim and each done event as its robot, and checks every status and stage it counts
with the observer's keys. The cost of one tag and one check is printed too. After every
stage row's stages (keyed or not) an outsider's samples go out, an unsigned done event
and the newest stage again unsigned, and an `auth check` line under the table says what
became of them: whether a stage followed the event, and every process's auth drops.

After the rows, a CPU table: per agent, CPU milliseconds per measured stage, split into
decode / plan / publish (the agent's own counters, served in its state reply) and its main
thread, Zenoh's runtime threads and its other threads (from /proc, so at the kernel's
10 ms tick over all stages), the coordinator's CPU per stage, and each agent's VmHWM.

Every row gives its samples and its timeouts: a stage whose statuses did not all arrive
within 5 s counts as a timeout and is not in the percentiles (which are over the samples
only); `distinct plans` counts the different joint actions the agents reported.

    python benchmarks/stage_latency.py [--agents 3 10 20 30] [--stages 200] [--router] [--auth]
        [--planner P] [--rooms R]

`--planner P` makes every replica run planner P (the coordinator's `--planner`, carried
in every stage input); `--rooms R` sets the generated office's size for more than 3
agents (16 rooms: a medium office, ~26 sectors).
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack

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


PLAIN_N = 1000  # puts per plain-latency row
_TARGETS = {10: "p50 <= 4", 20: "p50 <= 8, p99 <= 15"}  # issue 18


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
    keyed: bool = False  # every process authenticating (--auth)
    # statuses and stages of the measured stages that the observer's keys did not
    # authenticate as their agent's or the coordinator's (never counted as arrived)
    unauthentic: int = 0
    unsigned_event: str = "-"  # an unsigned done event after the run: "accepted" or "dropped"
    co_drops: dict = field(default_factory=dict)  # the coordinator's drop counters, at the end
    agent_drops: dict = field(default_factory=dict)  # robot -> its drop counters (None: no reply)
    # per agent, CPU ms per measured stage: decode / plan / publish (the agent's own
    # counters), main thread, Zenoh's runtime threads, other threads (callbacks, watch)
    agent_cpu: list[dict] = field(default_factory=list)
    agent_hwm: list[float] = field(default_factory=list)  # each agent's VmHWM, MiB, at the end
    co_cpu: float = 0.0  # the coordinator's CPU ms per measured stage, all its threads


class _Listener:
    """What this process hears: every agent's status and the coordinator's stages, each
    checked with the observer's keys (which accept everything when there are none)."""

    def __init__(self, ring: Keyring) -> None:
        self.ring = ring
        self.cond = threading.Condition()
        self.got: dict[tuple[int, int], set[int]] = {}
        self.acts: dict[tuple[int, int], dict[int, str]] = {}
        self.seen: dict[tuple[int, int], float] = {}  # stage -> when it arrived
        self.current = (0, 0)
        self.last_stage = b""  # the newest stage's payload, as sent
        self.unauthentic = 0

    def on_status(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), Status)
        except DecodeError:
            return
        with self.cond:
            if not self.ring.check(sample, agent_role(st.robot)):
                self.unauthentic += 1
                return
            self.got.setdefault((st.epoch, st.stage), set()).add(st.robot)
            self.acts.setdefault((st.epoch, st.stage), {})[st.robot] = st.action
            self.cond.notify_all()

    def on_stage(self, sample) -> None:
        now = time.perf_counter()
        payload = sample.payload.to_bytes()
        try:
            m = decode(payload, Stage)
        except DecodeError:
            return
        with self.cond:
            if not self.ring.check(sample, "coordinator"):
                self.unauthentic += 1
                return
            self.seen.setdefault((m.epoch, m.stage), now)
            if (m.epoch, m.stage) > self.current:
                self.current, self.last_stage = (m.epoch, m.stage), payload
            self.cond.notify_all()

    def wait_all(self, robots: list[int], after: tuple[int, int] | None, timeout: float) -> bool:
        """Until every robot's status of the current stage (one after `after`) has arrived."""
        with self.cond:
            return self.cond.wait_for(lambda: (after is None or self.current > after) and
                                      self.got.get(self.current, set()) >= set(robots), timeout)

    def plans(self, robots: list[int]) -> set:
        with self.cond:
            return {tuple(sorted(a.items())) for a in self.acts.values() if set(a) >= set(robots)}


class _Finisher:
    """This process as worldsim (poses) and as every robot's finisher (done events), each
    sample tagged with its role's keys when the run has them."""

    def __init__(self, s, world, robots: list[int], tk: TeamKeys | None, seed: int) -> None:
        self.world, self.robots, self.rng = world, robots, random.Random(seed)
        self.rings = {role: tk.keyring(role) if tk else Keyring.none()
                      for role in ["worldsim", *map(agent_role, robots)]}
        self.pubs = {r: s.declare_publisher(keys.pose("default", r)) for r in robots}
        self.evs = {r: s.declare_publisher(keys.event("default", r), express=True)
                    for r in robots}
        self.starts = {r.id: r for r in world.robots}
        self.pos = {r: (self.starts[r].position.x, self.starts[r].position.y) for r in robots}
        self.tick = 0

    def move(self) -> None:
        """Every robot to a new point of its start sector, 0.4 m from its walls."""
        for r in self.robots:
            sec = self.world.sector(self.starts[r].sector)
            self.pos[r] = (round(self.rng.uniform(sec.xmin + 0.4, sec.xmax - 0.4), 3),
                           round(self.rng.uniform(sec.ymin + 0.4, sec.ymax - 0.4), 3))

    def poses(self) -> None:
        self.tick += 1
        for r in self.robots:
            msg = encode(Pose("worldsim", r, self.tick * 0.05, self.tick, self.pos[r][0],
                              self.pos[r][1], 0.0, self.starts[r].sector))
            self.pubs[r].put(msg, attachment=self.rings["worldsim"].tag(
                keys.pose("default", r), msg, _POSE_READERS))

    def done(self, r: int, sid: tuple[int, int], signed: bool = True) -> None:
        """Robot r's done event for stage `sid`, from where it stands now."""
        msg = encode(Event(str(r), r, sid[0], sid[1], "done", self.starts[r].sector,
                           qpos(self.pos[r][0]), qpos(self.pos[r][1])))
        ring = self.rings[agent_role(r)] if signed else Keyring.none()
        self.evs[r].put(msg, attachment=ring.tag(keys.event("default", r), msg, ["coordinator"]))


_POSE_READERS = ("coordinator", "observer")  # as worldsim tags them


def _start_team(sup: Supervisor, world_name: str, robots: list[int], router: str | None,
                ep: list[str], log: str, kflag, planner: str = "game") -> None:
    """The coordinator (its stage inputs name `planner`) and one agent per robot, each
    with its role's --key-file if any."""
    sup.start("coordinator", python_cmd(
        "coordinator", "--world", world_name, "--robots", str(len(robots)),
        "--planner", planner, *_flags(router, ep[1], ep[0]), "--log", log,
        *kflag("coordinator"))).wait_ready(30)
    for i, r in enumerate(robots):
        sup.start(f"agent-{r}", python_cmd("agent", "--id", str(r), "--world", world_name,
                                            *_flags(router, ep[2 + i], ep[0], ep[1]),
                                            "--quiet", *kflag(agent_role(r))))
    for r in robots:
        sup.get(f"agent-{r}").wait_ready(30)


def _warm_up(heard: _Listener, fin: _Finisher) -> None:
    """Poses until the coordinator's first stage arrives."""
    deadline = time.monotonic() + 30
    while heard.current == (0, 0) and time.monotonic() < deadline:
        fin.poses()
        time.sleep(0.05)


def _measure(heard: _Listener, fin: _Finisher, stages: int, out: StageRun) -> None:
    """`stages` times: move every robot, publish the poses and one robot's done event,
    wait for the new stage and every agent's status of it."""
    robots = fin.robots
    for k in range(stages):
        heard.wait_all(robots, None, 5)
        sid = heard.current
        fin.move()
        fin.poses()
        t0 = time.perf_counter()
        fin.done(robots[k % len(robots)], sid)
        if heard.wait_all(robots, sid, 5):
            out.lat.append((time.perf_counter() - t0) * 1000.0)
        else:
            out.timeouts += 1
        with heard.cond:
            if heard.current > sid:
                out.co_lat.append((heard.seen[heard.current] - t0) * 1000.0)
            else:
                out.co_timeouts += 1
    out.plans = heard.plans(robots)
    out.unauthentic = heard.unauthentic


_TICK = os.sysconf("SC_CLK_TCK")
_ZENOH_THREADS = ("rx-", "tx-", "app-", "net-", "acc-")  # Zenoh's runtime threads' names


def _threads_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of a process's threads: main, Zenoh's runtimes, the others."""
    out = {"main": 0.0, "zenoh": 0.0, "other": 0.0}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        f = stat.rsplit(")", 1)[1].split()
        cpu = (int(f[11]) + int(f[12])) / _TICK
        key = ("main" if int(tid) == pid else
               "zenoh" if name.startswith(_ZENOH_THREADS) else "other")
        out[key] += cpu
    return out


def _hwm_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024
    return 0.0


def _agent_counters(s, r: int) -> dict:
    """An agent's own CPU counters (agent.node._Cpu) from its state reply."""
    for ok in _replies(s, keys.agent_state("default", r)):
        return msgpack.unpackb(ok.payload.to_bytes(), raw=False).get("cpu", {})
    return {}


def _cpu_before(s, sup: Supervisor, robots: list[int]) -> dict:
    return {"agents": {r: (_agent_counters(s, r), _threads_cpu(sup.get(f"agent-{r}").pid))
                       for r in robots},
            "co": sum(_threads_cpu(sup.get("coordinator").pid).values())}


def _cpu_after(s, sup: Supervisor, robots: list[int], before: dict, out: StageRun) -> None:
    """Per agent and for the coordinator, CPU ms per measured stage since `before`."""
    n = max(1, len(out.lat) + out.timeouts)
    for r in robots:
        pid = sup.get(f"agent-{r}").pid
        c0, t0 = before["agents"][r]
        c1, t1 = _agent_counters(s, r), _threads_cpu(pid)
        row = {k: (c1.get(k, 0.0) - c0.get(k, 0.0)) * 1000 / n for k in ("decode", "plan", "publish")}
        row |= {k: (t1[k] - t0[k]) * 1000 / n for k in t1}
        row["planned"] = c1.get("stages", 0) - c0.get("stages", 0)
        out.agent_cpu.append(row)
        out.agent_hwm.append(_hwm_mib(pid))
    co = sup.get("coordinator").pid
    out.co_cpu = (sum(_threads_cpu(co).values()) - before["co"]) * 1000 / n


def _forge(s, heard: _Listener, fin: _Finisher, out: StageRun) -> None:
    """After the measured stages, what an outsider without keys gets: an unsigned done
    event (does a stage follow?), then the newest stage again, unsigned (every agent
    with keys counts it as auth:stage); then every process's drop counters."""
    robots = fin.robots
    heard.wait_all(robots, None, 5)
    sid = heard.current
    fin.move()
    fin.poses()
    fin.done(robots[0], sid, signed=False)
    out.unsigned_event = "accepted" if heard.wait_all(robots, sid, 3) else "dropped"
    s.put(keys.stage("default"), heard.last_stage)
    time.sleep(0.5)
    for ok in _replies(s, keys.state("default")):
        out.co_drops = msgpack.unpackb(ok.payload.to_bytes(), raw=False).get("drops", {})
    for r in robots:
        out.agent_drops[r] = None
        for ok in _replies(s, keys.agent_state("default", r)):
            ok_auth = heard.ring.check(ok, agent_role(r))
            d = msgpack.unpackb(ok.payload.to_bytes(), raw=False)
            out.agent_drops[r] = d.get("drops", {}) if ok_auth else {"unauthentic reply": 1}


def _replies(s, key: str, timeout: float = 3.0):
    """The successful replies to a get on `key`."""
    from zenoh.handlers import FifoChannel

    for rep in s.get(key, FifoChannel(16), timeout=timeout):
        if getattr(rep, "ok", None) is not None:
            yield rep.ok


def stage_latency(world_name: str, n_agents: int, stages: int, router: str | None = None,
                  seed: int = 1, auth: bool = False, planner: str = "game") -> StageRun:
    """Event -> every agent's status of the new stage, and event -> the stage itself;
    every process a client of `router` when given, else peers; with `auth`, every
    process (this one as worldsim, the finishers and the observer) authenticating."""
    world = load_world(world_name)
    robots = [r.id for r in world.robots[:n_agents]]
    ports = free_ports(2 + n_agents)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    out = StageRun(keyed=auth)
    with tempfile.TemporaryDirectory(prefix="stage-bench-keys-") as kd, Supervisor() as sup:
        tk, kflag = _bench_keys(world, auth, Path(kd))
        with open_session(_zenoh(router, ep[0])) as s:
            heard = _Listener(tk.keyring("observer") if tk else Keyring.none())
            fin = _Finisher(s, world, robots, tk, seed)
            bare = keys.alive("default", "worldsim")
            token = s.liveliness().declare_token(keys.alive(
                "default", "worldsim", None,
                fin.rings["worldsim"].token_proof(bare, ["coordinator"])))
            s.declare_subscriber(keys.all_status("default"), heard.on_status)
            s.declare_subscriber(keys.stage("default"), heard.on_stage)
            _start_team(sup, world_name, robots, router, ep,
                        f"/tmp/stage-bench-{ports[1]}.log", kflag, planner)
            _warm_up(heard, fin)
            before = _cpu_before(s, sup, robots)
            _measure(heard, fin, stages, out)
            _cpu_after(s, sup, robots, before, out)
            _forge(s, heard, fin, out)
            token.undeclare()
    return out


def _bench_keys(world, auth: bool, d: Path):
    """(team keys, role -> its --key-file flags) for an authenticated run, the key files
    written to `d`; else (None, no flags)."""
    if not auth:
        return None, lambda role: []
    tk = TeamKeys.fresh("default", [r.id for r in world.robots])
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


def _auth_line(what: str, res: StageRun) -> str:
    """What the keys did in one run: the drops that show who checked what."""
    def auth_drops(d: dict) -> str:
        a = {k: v for k, v in sorted(d.items())
             if k.startswith("auth") or "forged" in k or "unauth" in k}
        return ", ".join(f"{k} {v}" for k, v in a.items()) or "none"

    agents = "; ".join(f"agent {r}: {auth_drops(d) if d is not None else 'no reply'}"
                       for r, d in sorted(res.agent_drops.items()))
    return (f"auth check ({what}): {'keys' if res.keyed else 'no keys'}; samples the observer "
            f"key did not authenticate {res.unauthentic}; unsigned done event "
            f"{res.unsigned_event}; auth drops after an unsigned stage: coordinator "
            f"{auth_drops(res.co_drops)}; {agents}")


def _generated(robots: int, rooms: int = 30) -> str:
    """A generated office (30 rooms: about 100 vertices) with enough robots, as a
    temporary file."""
    import json
    import tempfile

    from shared.core.worldgen import generate, to_json

    f = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False)
    json.dump(to_json(generate(rooms=rooms, seed=1, robots=robots)), f)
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


_CPU_HEAD = ("CPU ms per stage, per agent (median over agents, max in brackets); VmHWM at the "
             "end of the row\n| row | agents | decode | plan | publish | main thread | "
             "Zenoh threads | other threads | coordinator | agent VmHWM MiB (median, max) |\n"
             "|---|---|---|---|---|---|---|---|---|---|\n")


def _cpu_row(what: str, n: int, res: StageRun) -> str:
    def col(k: str) -> str:
        xs = [c[k] for c in res.agent_cpu]
        return f"{statistics.median(xs):.2f} ({max(xs):.2f})" if xs else "-"

    h = res.agent_hwm
    mem = f"{statistics.median(h):.1f}, {max(h):.1f}" if h else "-"
    return (f"| {what} | {n} | {col('decode')} | {col('plan')} | {col('publish')} | {col('main')} "
            f"| {col('zenoh')} | {col('other')} | {res.co_cpu:.2f} | {mem} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[3, 10, 20, 30])
    ap.add_argument("--stages", type=int, default=200)
    ap.add_argument("--router", action="store_true",
                    help="also measure every path with all processes clients of a nashteam router")
    ap.add_argument("--auth", action="store_true",
                    help="also measure every stage path with every process authenticating")
    ap.add_argument("--planner", default="game",
                    help="the planner every replica runs (the coordinator's --planner)")
    ap.add_argument("--rooms", type=int, default=30,
                    help="rooms of the generated office used for more than 3 agents")
    a = ap.parse_args()
    if a.auth:
        tag_us, check_us = tag_cost()
        print(f"auth: tagging a 600-byte stage for 11 readers {tag_us:.1f} µs, "
              f"checking one tag {check_us:.1f} µs", flush=True)
    with Supervisor() as routers:
        router = _start_router(routers) if a.router else None
        modes = [("peer to peer", None)] + ([("clients via router", router)] if router else [])
        t_start = time.monotonic()
        print(f"{a.stages} stages per row; planner {a.planner}; percentiles over the samples only")
        print("| path | agents | samples | timeouts | distinct plans | p50 ms | p99 ms | target |")
        print("|---|---|---|---|---|---|---|---|")
        for how, r in modes:
            xs = plain_latency(PLAIN_N, router=r)
            print(_row(f"plain Zenoh put -> callback ({how})", "-", xs,
                       f"{PLAIN_N - len(xs)} lost"), flush=True)
        checks, cpu_rows = [], []
        for n in a.agents:
            world = "paper-office" if n <= 3 else _generated(n, a.rooms)
            label = "paper-office" if n <= 3 else f"generated office, {a.rooms} rooms"
            for how, r in modes:
                for auth in (False, True) if a.auth else (False,):
                    res = stage_latency(world, n, a.stages, router=r, auth=auth,
                                        planner=a.planner)
                    what = f"{label}, {how}" + (", authenticated" if auth else "")
                    print(_row(f"done event -> coordinator's stage received ({what})", n,
                               res.co_lat, res.co_timeouts))
                    print(_row(f"done event -> all agents hold the new action ({what})", n,
                               res.lat, res.timeouts, len(res.plans),
                               _TARGETS.get(n, "-")), flush=True)
                    checks.append(_auth_line(what, res))
                    cpu_rows.append(_cpu_row(what, n, res))
        print("\n".join(["", *checks]))
        print("\n" + _CPU_HEAD + "\n".join(cpu_rows))
        print(f"load average {Path('/proc/loadavg').read_text().strip()}")
        print(f"run time {time.monotonic() - t_start:.0f} s")

if __name__ == "__main__":
    main()
