"""A small supervisor for child processes: own process groups, readiness, escalation.

Each child runs in its own session (process group), so a signal reaches it and its
children and never the supervisor. Readiness is a line on the child's stdout that
starts with `READY` (every nashteam process prints one when its Zenoh entities are
declared). Stopping escalates SIGINT, then SIGTERM, then SIGKILL, and always reaps.

A child never outlives its supervisor: it is told the supervisor's pid
(`NASHTEAM_PARENT_PID`), and a nashteam child binds itself to it at start
(`shared.wire.runtime.bind_to_parent`: a parent-death signal and a watch of its parent
pid), so it stops when the supervisor dies, whatever signal killed it.
"""

from __future__ import annotations

import os
import queue
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable

__all__ = ["Child", "Supervisor", "free_ports", "READY", "python_cmd", "PARENT_ENV",
           "PDEATHSIG_ENV"]

READY = "READY"
PARENT_ENV = "NASHTEAM_PARENT_PID"  # the supervisor's pid, for the child's parent watch
PDEATHSIG_ENV = "NASHTEAM_PDEATHSIG"  # "1": the child may ask for a parent-death signal


def python_cmd(*args: str) -> list[str]:
    """The command `nashteam ARGS` by this interpreter's installed entry point.

    Never `python -m shared.cli`: that puts the current directory first on sys.path, so
    a `shared/` folder there would be imported instead of the package. Without an entry
    point (not installed) it runs the same interpreter with -P (no such path entry)."""
    script = Path(sys.executable).with_name("nashteam")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script), *args]
    return [sys.executable, "-P", "-m", "shared.cli", *args]


def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (held open together while chosen).

    Drawn below the kernel's ephemeral range when there is room: a port from that range
    (what binding port 0 gives) can be taken by any process's outgoing connection between
    being chosen here and being listened on, which failed a test's listener now and then."""
    low, high = _below_ephemeral()
    rng = random.Random()  # seeded from the OS: concurrent test runs draw apart
    socks: list[socket.socket] = []
    try:
        for _ in range(50 * n):
            if len(socks) == n:
                break
            s = socket.socket()
            try:
                s.bind(("127.0.0.1", rng.randrange(low, high) if high > low else 0))
            except OSError:  # in use (or in TIME_WAIT): draw again
                s.close()
                continue
            socks.append(s)
        if len(socks) < n:
            raise OSError(f"no {n} free TCP ports on 127.0.0.1 in {low}-{high}")
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _below_ephemeral() -> tuple[int, int]:
    """Ports from 10000 up to the start of the ephemeral range (empty: use port 0)."""
    try:
        first = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return (0, 0)
    return (10000, first) if first - 10000 >= 1000 else (0, 0)


@dataclass
class Child:
    """One supervised process; its stdout lines are kept and can be waited on."""

    name: str
    cmd: list[str]
    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)
    log: IO[str] | None = None
    _q: "queue.Queue[str | None]" = field(default_factory=queue.Queue)
    _cond: threading.Condition = field(default_factory=threading.Condition)
    on_line: Callable[[str, str], None] | None = None
    pump: threading.Thread | None = None

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.rstrip("\n")
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
            if self.log is not None:
                self.log.write(line + "\n")
                self.log.flush()
            if self.on_line is not None:
                self.on_line(self.name, line)
        with self._cond:
            self._cond.notify_all()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_line(self, pred: Callable[[str], bool], timeout: float) -> str:
        """The first stdout line satisfying pred; TimeoutError after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if pred(line):
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{self.name}: no matching line within {timeout} s "
                                       f"(exit {self.proc.poll()}); last lines: {self.lines[-5:]}")
                if not self.alive() and seen == len(self.lines):
                    raise RuntimeError(f"{self.name} exited with {self.proc.returncode} "
                                       f"before the line; last lines: {self.lines[-10:]}")
                self._cond.wait(min(left, 0.2))

    def wait_ready(self, timeout: float = 20.0) -> str:
        return self.wait_line(lambda s: s.startswith(READY), timeout)

    def signal(self, sig: int) -> None:
        """Send sig to the child's whole process group."""
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace: float = 5.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL (each after `grace` s); reap; return code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not self.alive():
                break
            self.signal(sig)
            try:
                self.proc.wait(timeout=grace if sig != signal.SIGKILL else 10)
            except subprocess.TimeoutExpired:
                continue
        rc = self.proc.wait()
        return rc


class Supervisor:
    """Starts children and guarantees they are all stopped and reaped on exit."""

    def __init__(self, env: dict | None = None, cwd: str | Path | None = None,
                 log_dir: Path | None = None, on_line: Callable[[str, str], None] | None = None):
        self.children: list[Child] = []
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.cwd = cwd
        self.log_dir = log_dir
        self.on_line = on_line

    def start(self, name: str, cmd: list[str], env: dict | None = None) -> Child:
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = open(self.log_dir / f"{name}.log", "w", encoding="utf-8")
        # a parent-death signal is sent when the *thread* that forked dies: only ask for
        # one from the main thread (the pid watch covers the others)
        bind = {PARENT_ENV: str(os.getpid()),
                PDEATHSIG_ENV: "1" if threading.current_thread() is threading.main_thread() else "0"}
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                bufsize=1, env={**self.env, **bind, **(env or {})}, cwd=self.cwd,
                                start_new_session=True)
        child = Child(name, cmd, proc, log=log, on_line=self.on_line)
        child.pump = threading.Thread(target=child._pump, name=f"pump-{name}", daemon=True)
        child.pump.start()
        self.children.append(child)
        return child

    def get(self, name: str) -> Child:
        for c in reversed(self.children):
            if c.name == name:
                return c
        raise KeyError(name)

    def kill_all(self) -> None:
        """SIGKILL every live child's process group at once (a second interrupt)."""
        for c in self.children:
            if c.alive():
                c.signal(signal.SIGKILL)

    def stop_all(self, grace: float = 5.0) -> dict[str, int]:
        """Stop every child, newest first; return their exit codes by name."""
        codes: dict[str, int] = {}
        for c in reversed(self.children):
            codes[c.name] = c.stop(grace)
            if c.pump is not None:  # its last lines (a DROPS line, say) reach the log first
                c.pump.join(timeout=2.0)
            if c.log is not None:
                c.log.close()
        return codes

    def __enter__(self) -> "Supervisor":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
