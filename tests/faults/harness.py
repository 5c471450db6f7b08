"""A small API for fault tests: a team of real processes you can kill, hang and restart.

Every process (worldsim, the coordinator, one agent per robot) is a real OS process in
its own process group, started with `shared.wire.supervise` on explicit loopback endpoints
(so a restarted process listens where the others reconnect), and signalled by process
group (`Child.signal`), never by name. The harness timestamps every stdout line as it
arrives, so you can measure "signal sent -> coordinator reacted" without touching the
processes.

Tutorial::

    import signal
    from tests.faults.harness import Team

    def test_agent_two_dies_and_the_team_carries_on(tmp_path):
        with Team(tmp_path, world="paper-office") as team:
            team.start()                                   # all READY, observer connected
            team.wait_stage(lambda s: s.stage >= 3)        # parsed coordinator STAGE lines
            t_kill = team.signal("agent", 2, signal.SIGKILL)
            leave = team.wait_stage(lambda s: s.reason == "leave", after=t_kill)
            print("detected in", leave.t - t_kill, "s")    # measure, do not assert tightly
            end = team.wait_end(90)                        # the coordinator's END line
            assert end.status == "complete"
            robot2 = team.world_robot(2)                   # worldsim's world-state queryable
            assert abs(robot2["vel"]) < 0.02

Other verbs: `team.restart("agent", 2)` (same id, same endpoint), `team.signal(role, id,
signal.SIGSTOP / SIGCONT)`, `team.wait_line(role, id, pred)` for any process's stdout
(`ACT`/`EVENT` lines of agents), `team.wait_for(pred, timeout, what)` for any condition,
`team.coordinator_state()` / `team.agent_state(i)` / `team.world_state()` (the state
queryables, decoded), `team.put(key, payload)` to publish anything (bad input) from the
observer session, signed as the role that owns the key (the harness holds the run's team
keys, like `nashteam run`; `sign=False` for an outsider's sample), `team.door(door_id,
open)` to open or close a door at run time. Every process gets its role's key file
(`auth=False`: none, unauthenticated as before shared.wire.auth).
Each `with Team(...)` reaps every process it started, also when the test fails
(stopped processes are continued first, then SIGINT -> SIGTERM -> SIGKILL).
"""

from __future__ import annotations

import os
import re
import signal as _signal
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import msgpack

from shared.wire import keys
from shared.wire.auth import TeamKeys, agent_role, owner_of, write_key_files
from shared.wire.messages import Control, encode
from shared.wire.supervise import Child, Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.core.worldfile import load_world
from tests.waiting import wait_until

__all__ = ["Team", "StageLine", "EndLine", "Line", "monotonic_visited", "child_pids"]

_STAGE = re.compile(r"STAGE (\d+)\.(\d+) reason=(\w+) members=([\d,]*) visited=(\d+)/(\d+) "
                    r"tick=(\d+)")
_END = re.compile(r"END status=(\w+) stages=(\d+) visited=(\d+)/(\d+)(?: unreachable=(\S+))?")


@dataclass(frozen=True)
class Line:
    """One stdout line of one process, with the monotonic time the harness read it."""

    t: float
    name: str
    text: str


@dataclass(frozen=True)
class StageLine:
    """A parsed coordinator `STAGE` line."""

    t: float
    epoch: int
    stage: int
    reason: str
    members: tuple[int, ...]
    visited: int
    goal: int
    tick: int

    @property
    def sid(self) -> tuple[int, int]:
        return (self.epoch, self.stage)

    @classmethod
    def parse(cls, line: Line) -> "StageLine | None":
        m = _STAGE.match(line.text)
        if m is None:
            return None
        e, s, reason, members, vis, goal, tick = m.groups()
        return cls(line.t, int(e), int(s), reason,
                   tuple(int(x) for x in members.split(",") if x), int(vis), int(goal), int(tick))


@dataclass(frozen=True)
class EndLine:
    """A parsed coordinator `END` line."""

    t: float
    status: str
    stages: int
    visited: int
    goal: int
    unreachable: tuple[str, ...]

    @classmethod
    def parse(cls, line: Line) -> "EndLine | None":
        m = _END.match(line.text)
        if m is None:
            return None
        st, n, vis, goal, unr = m.groups()
        return cls(line.t, st, int(n), int(vis), int(goal), tuple(unr.split(",")) if unr else ())


def monotonic_visited(stages: list[StageLine]) -> bool:
    """The visited count never decreases along the coordinator's stages (nothing lost)."""
    return all(a.visited <= b.visited for a, b in zip(stages, stages[1:]))


@dataclass
class _Proc:
    role: str
    ident: int | None
    port: int
    child: Child | None = None
    generation: int = 0
    stopped: bool = False


class Team:
    """worldsim + coordinator + agents as processes, plus an observer Zenoh session.

    `world`: bundled name or file; `robots`: the world's first N; `lease_ms`: the Zenoh
    lease on every process (lower it to detect hangs faster); `worldsim_args` /
    `coordinator_args` / `agent_args`: extra flags for those roles.
    """

    def __init__(self, tmp: Path, world: str = "paper-office", robots: int | None = None, *,
                 lease_ms: int | None = None, seed: int = 0, team: str | None = None,
                 worldsim_args: tuple[str, ...] = (), coordinator_args: tuple[str, ...] = (),
                 agent_args: tuple[str, ...] = ("--quiet",), auth: bool = True):
        self.tmp = Path(tmp)
        self.world_name = world
        self.world = load_world(world)
        ids = [r.id for r in self.world.robots]
        self.robot_ids = ids[:robots] if robots is not None else ids
        self.team = team or f"f{uuid.uuid4().hex[:8]}"
        self.lease_ms = lease_ms
        self.seed = seed
        self.worldsim_args, self.coordinator_args = tuple(worldsim_args), tuple(coordinator_args)
        self.agent_args = tuple(agent_args)
        self.keys = TeamKeys.fresh(self.team, ids) if auth else None
        self.key_dir = self.tmp / "keys"
        if self.keys is not None:
            write_key_files(self.keys, self.key_dir)
        self.log_path = self.tmp / "stages.log"
        self.summary_path = self.tmp / "summary.json"
        ports = free_ports(3 + len(self.robot_ids))
        self._procs: dict[tuple[str, int | None], _Proc] = {
            ("worldsim", None): _Proc("worldsim", None, ports[0]),
            ("coordinator", None): _Proc("coordinator", None, ports[1]),
        }
        for i, rid in enumerate(self.robot_ids):
            self._procs[("agent", rid)] = _Proc("agent", rid, ports[3 + i])
        self._obs_port = ports[2]
        self.lines: list[Line] = []
        self._cond = threading.Condition()
        self.sup = Supervisor(cwd=self.tmp, log_dir=self.tmp / "logs", on_line=self._on_line)
        self.session = None

    # ---- lifecycle ------------------------------------------------------------

    def __enter__(self) -> "Team":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self, agents: bool = True, timeout: float = 30.0) -> "Team":
        """Start worldsim, the coordinator and (unless `agents` is False) every agent."""
        self.start_role("worldsim", timeout=timeout)
        self.start_role("coordinator", timeout=timeout)
        self._open_observer()
        if agents:
            for rid in self.robot_ids:
                self.start_role("agent", rid, wait=False)
            for rid in self.robot_ids:
                self.child("agent", rid).wait_ready(timeout)
        return self

    def start_role(self, role: str, ident: int | None = None, *, wait: bool = True,
                   timeout: float = 30.0, extra: tuple[str, ...] = ()) -> Child:
        """Start (or start again) one process on its fixed endpoint; wait for READY."""
        p = self._procs[(role, ident)]
        p.generation += 1
        p.stopped = False
        name = f"{role}{'' if ident is None else '-' + str(ident)}"
        if p.generation > 1:
            name += f".{p.generation}"
        p.child = self.sup.start(name, python_cmd(*self._cmd(p), *extra))
        if wait:
            p.child.wait_ready(timeout)
        return p.child

    def restart(self, role: str, ident: int | None = None, **kw) -> Child:
        """Start a process again with the same id and endpoint (the old one must be gone)."""
        old = self.child(role, ident)
        if old.alive():
            raise RuntimeError(f"{old.name} is still running")
        return self.start_role(role, ident, **kw)

    def close(self) -> None:
        for p in self._procs.values():
            if p.child is not None and p.stopped:
                p.child.signal(_signal.SIGCONT)
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
            self.session = None
        self.sup.stop_all(grace=3.0)

    def _cmd(self, p: _Proc) -> list[str]:
        common = ["--team", self.team, "--listen", self._ep(p.port)]
        if self.keys is not None:
            role = agent_role(p.ident) if p.role == "agent" else p.role
            common += ["--key-file", str(self.key_dir / f"{role}.key")]
        if self.lease_ms is not None:
            common += ["--lease-ms", str(self.lease_ms)]
        ws = self._ep(self._procs[("worldsim", None)].port)
        co = self._ep(self._procs[("coordinator", None)].port)
        n = str(len(self.robot_ids))
        if p.role == "worldsim":
            return ["worldsim", "--world", self.world_name, "--seed", str(self.seed),
                    "--robots", n, "--lockstep", *common, *self.worldsim_args]
        if p.role == "coordinator":
            return ["coordinator", "--world", self.world_name, "--robots", n,
                    "--log", str(self.log_path), "--summary", str(self.summary_path),
                    "--connect", ws, *common, *self.coordinator_args]
        # agents also connect to the observer, so its link to them comes back when they do
        obs = self._ep(self._obs_port)
        return ["agent", "--id", str(p.ident), "--world", self.world_name, "--connect", ws,
                "--connect", co, "--connect", obs, *common, *self.agent_args]

    @staticmethod
    def _ep(port: int) -> str:
        return f"tcp/127.0.0.1:{port}"

    def _open_observer(self) -> None:
        # agents dial the observer, it does not dial them: with links dialled both ways, a
        # link whose lease expired on one side only (a SIGSTOPped agent) is re-added to the
        # stale transport when the agent comes back, and the observer never hears from it
        # again (eclipse-zenoh/zenoh#2806)
        eps = tuple(self._ep(p.port) for p in self._procs.values() if p.role != "agent")
        z = ZenohArgs(team=self.team, listen=(self._ep(self._obs_port),), connect=eps,
                      lease_ms=self.lease_ms or 2000)
        self.session = open_session(z)

    # ---- processes and signals -----------------------------------------------

    def child(self, role: str, ident: int | None = None) -> Child:
        p = self._procs[(role, ident)]
        if p.child is None:
            raise KeyError(f"{role} {ident} was never started")
        return p.child

    def signal(self, role: str, ident: int | None = None, sig: int = _signal.SIGKILL) -> float:
        """Send `sig` to one process's group; the monotonic time just before sending.

        SIGKILL also reaps the process; SIGSTOP/SIGCONT are remembered so teardown can
        continue a stopped process before stopping it.
        """
        p = self._procs[(role, ident)]
        t = time.monotonic()
        p.child.signal(sig)
        if sig == _signal.SIGSTOP:
            p.stopped = True
        elif sig == _signal.SIGCONT:
            p.stopped = False
        elif sig == _signal.SIGKILL:
            p.child.proc.wait(timeout=10)
        return t

    def kill(self, role: str, ident: int | None = None) -> float:
        return self.signal(role, ident, _signal.SIGKILL)

    # ---- lines ------------------------------------------------------------------

    def _on_line(self, name: str, text: str) -> None:
        with self._cond:
            self.lines.append(Line(time.monotonic(), name, text))
            self._cond.notify_all()

    def _wait(self, pick: Callable[[Line], object], timeout: float, what: str, after: float):
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for ln in self.lines[seen:]:
                    if ln.t >= after:
                        got = pick(ln)
                        if got is not None and got is not False:
                            return got
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0:
                    tail = [f"{x.name}: {x.text}" for x in self.lines[-12:]]
                    raise TimeoutError(f"no {what} within {timeout} s; last lines: {tail}")
                self._cond.wait(min(left, 0.2))

    def _is(self, line: Line, role: str, ident: int | None) -> bool:
        base = f"{role}{'' if ident is None else '-' + str(ident)}"
        return line.name == base or line.name.startswith(base + ".")

    def wait_line(self, role: str, ident: int | None, pred: Callable[[str], bool],
                  timeout: float = 30.0, after: float = 0.0) -> Line:
        """The first stdout line of (role, ident), read at or after `after`, matching pred."""
        return self._wait(lambda ln: ln if self._is(ln, role, ident) and pred(ln.text) else None,
                          timeout, f"{role} {ident} line", after)

    def stages(self) -> list[StageLine]:
        """Every coordinator STAGE line so far (all coordinator generations), in order."""
        with self._cond:
            out = [StageLine.parse(ln) for ln in self.lines if self._is(ln, "coordinator", None)]
        return [s for s in out if s is not None]

    def wait_stage(self, pred: Callable[[StageLine], bool] = lambda s: True,
                   timeout: float = 30.0, after: float = 0.0) -> StageLine:
        """The first STAGE line read at or after `after` satisfying pred."""
        def pick(ln: Line):
            if not self._is(ln, "coordinator", None):
                return None
            s = StageLine.parse(ln)
            return s if s is not None and pred(s) else None
        return self._wait(pick, timeout, "matching STAGE line", after)

    def wait_end(self, timeout: float = 90.0) -> EndLine:
        """The coordinator's END line (the run is over)."""
        return self._wait(lambda ln: EndLine.parse(ln) if self._is(ln, "coordinator", None)
                          else None, timeout, "END line", 0.0)

    def agent_lines(self, ident: int, prefix: str = "", after: float = 0.0) -> list[Line]:
        with self._cond:
            return [ln for ln in self.lines if self._is(ln, "agent", ident) and ln.t >= after
                    and ln.text.startswith(prefix)]

    # ---- conditions -----------------------------------------------------------------

    @staticmethod
    def wait_for(pred: Callable[[], object], timeout: float, what: str,
                 interval: float = 0.05):
        """Poll pred until it returns something truthy; TimeoutError naming `what`."""
        return wait_until(pred, timeout, what, interval)

    # ---- the wire ---------------------------------------------------------------------

    def query(self, key: str, timeout: float = 3.0) -> list[dict]:
        """Every reply to a get on `key`, msgpack-decoded (errors and garbage skipped)."""
        out = []
        for r in self.session.get(key, timeout=timeout):
            if r.ok is None:
                continue
            try:
                out.append(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False))
            except Exception:
                pass
        return out

    def _one(self, key: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            got = self.query(key, timeout=min(2.0, max(0.2, deadline - time.monotonic())))
            if got:
                return got[0]
            if time.monotonic() > deadline:
                raise TimeoutError(f"no reply on {key} within {timeout} s")

    def coordinator_state(self, timeout: float = 5.0) -> dict:
        return self._one(keys.state(self.team), timeout)

    def world_state(self, timeout: float = 5.0) -> dict:
        return self._one(keys.world_state(self.team), timeout)

    def agent_state(self, ident: int, timeout: float = 5.0) -> dict:
        return self._one(keys.agent_state(self.team, ident), timeout)

    def world_robot(self, ident: int) -> dict:
        return next(r for r in self.world_state()["robots"] if r["id"] == ident)

    def put(self, key: str, payload: bytes, sign: bool = True, as_role: str | None = None,
            **kw) -> None:
        """Publish on `key`; signed (for every reader) as `as_role`, else as the role that
        owns the key, unless `sign` is False or the team runs without keys. `kw` go to
        Zenoh's put (e.g. congestion_control)."""
        self.session.put(key, payload, attachment=self.attachment(key, payload, as_role)
                         if sign else None, **kw)

    def attachment(self, key: str, payload: bytes, as_role: str | None = None) -> bytes | None:
        """The attachment a member of role `as_role` (default: the key's owner) would send."""
        role = as_role or owner_of(key)
        if self.keys is None or role not in self.keys.roles:
            return None
        return self.keys.keyring(role).tag(key, payload, self.keys.roles)

    def clock(self, verb: str) -> None:
        """Hold ("pause") or release ("resume") the world's clock (worldsim's control key)."""
        self.put(keys.control(self.team, verb), encode(Control(sender="test", verb=verb)))

    def door(self, door: str, open: bool) -> None:
        """Open or close a door at run time (worldsim's control key)."""
        self.put(keys.control(self.team, "door"),
                 encode(Control(sender="test", verb="door", door=door, open=open)))

    def subscribe(self, key: str, sink: Callable) -> None:
        """Call sink(sample) for every sample on key (keep the work in sink tiny)."""
        self.session.declare_subscriber(key, sink)

    def pid(self, role: str, ident: int | None = None) -> int:
        return self.child(role, ident).pid

    def alive(self, role: str, ident: int | None = None) -> bool:
        return self.child(role, ident).alive()

    def exit_code(self, role: str, ident: int | None = None, timeout: float = 10.0) -> int:
        return self.child(role, ident).proc.wait(timeout=timeout)


def env_repeat(default: int = 1) -> int:
    """How often a repeated scenario runs (FAULTS_REPEAT, for measurement by hand)."""
    try:
        return max(1, int(os.environ.get("FAULTS_REPEAT", default)))
    except ValueError:
        return default


def child_pids(pid: int) -> list[int]:
    """The pids whose parent is `pid` (from /proc, as anyone on the host can read them)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(d.name))
    return out

