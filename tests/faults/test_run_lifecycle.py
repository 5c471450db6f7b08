"""`nashteam run` never leaves a process behind, whatever happens to it, and starts its
children by the installed entry point (a `shared/` folder in the current directory is
never imported instead of the package)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from shared.wire.supervise import python_cmd
from tests.faults.harness import child_pids

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is dead, only not reaped


class _Run:
    """`nashteam run tiny` (or `world`) in its own session, its stdout read line by line."""

    def __init__(self, tmp: Path, *extra: str, cwd: Path | None = None, world: str = "tiny"):
        self.proc = subprocess.Popen(
            python_cmd("run", world, "--run-dir", str(tmp / "run"), "--no-report",
                       "--timeout", "120", *extra),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd or tmp,
            start_new_session=True)
        self.lines: list[str] = []

    def wait_for(self, prefix: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if line.startswith(prefix):
                return line
            if time.monotonic() > deadline:
                break
        raise AssertionError(f"no {prefix!r} line; got {self.lines[-20:]}")

    def finish(self, timeout: float = 150.0) -> tuple[int, str]:
        """Wait for the run's status line and its exit: (exit code, all it printed)."""
        self.wait_for("status:", timeout)
        rc = self.proc.wait(30)
        return rc, "\n".join(self.lines) + self.proc.stdout.read()

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)
        self.proc.stdout.close()


def _gone_within(pids: list[int], timeout: float) -> float:
    t0 = time.monotonic()
    while any(_alive(p) for p in pids):
        if time.monotonic() - t0 > timeout:
            left = [p for p in pids if _alive(p)]
            for p in left:  # do not leave them to the next test either
                os.kill(p, signal.SIGKILL)
            raise AssertionError(f"children {left} outlived `nashteam run`")
        time.sleep(0.05)
    return time.monotonic() - t0


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT-twice", "SIGKILL", "SIGHUP"])
def test_every_child_dies_with_nashteam_run(tmp_path, how):
    run = _Run(tmp_path)
    try:
        run.wait_for("STAGE")
        kids = child_pids(run.proc.pid)
        assert len(kids) == 4, kids  # worldsim, coordinator, two agents
        t0 = time.monotonic()
        if how == "SIGINT-twice":
            run.proc.send_signal(signal.SIGINT)
            time.sleep(0.05)
            run.proc.send_signal(signal.SIGINT)
        else:
            run.proc.send_signal(getattr(signal, how))
        rc = run.proc.wait(30)
        took = _gone_within(kids, 15.0)
        print(f"\n{how}: launcher exit {rc} after {time.monotonic() - t0:.2f} s, "
              f"children gone {took:.2f} s after that")
        if how != "SIGKILL":
            assert rc == 130, run.lines[-10:]
        if how == "SIGINT-twice":
            assert time.monotonic() - t0 < 5.0  # the second interrupt does not wait the ladder
    finally:
        run.close()


def test_run_works_from_a_folder_that_has_its_own_shared_package(tmp_path):
    fake = tmp_path / "shared"
    (fake / "core").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "cli.py").write_text("raise SystemExit('the wrong shared package')\n")
    run = _Run(tmp_path)
    try:
        run.wait_for("status:", 120)
        rc = run.proc.wait(30)
    finally:
        run.close()
    assert rc == 0, run.lines[-20:]
    assert "status: complete" in run.lines
    assert not any("Traceback" in ln or "wrong shared" in ln for ln in run.lines)


def _agent_pid(launcher: int, rid: int) -> int:
    for pid in child_pids(launcher):
        try:
            args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:  # gone since it was listed
            continue
        if b"agent" in args and b"--id" in args and args[args.index(b"--id") + 1] == b"%d" % rid:
            return pid
    raise AssertionError(f"no agent {rid} among the launcher's children")


def test_an_agent_killed_under_nashteam_run_is_a_fault_the_team_absorbs(tmp_path):
    """Killing a robot's process is how a user injects a robot's death: the run goes on
    without it (said once) and ends with the survivors' outcome, not a stopped team."""
    run = _Run(tmp_path, world="paper-office")
    try:
        run.wait_for("STAGE")
        os.kill(_agent_pid(run.proc.pid, 2), signal.SIGKILL)
        rc, out = run.finish()
    finally:
        run.close()
    assert "warning: agent-2 exited (-9) before the end; the team carries on without it" in out
    # the survivors' outcome (complete, or unreachable where robot 2's body closes a door:
    # when it dies depends on the load; tests/faults/test_completion.py checks outcomes)
    status = next(ln for ln in run.lines if ln.startswith("status:"))
    assert status in ("status: complete", "status: unreachable") or \
        status.startswith("status: unreachable ("), run.lines[-20:]
    assert rc == (0 if status == "status: complete" else 3)
    assert "exited unexpectedly" not in out


def test_an_agent_killed_while_starting_does_not_hold_the_team(tmp_path):
    """A robot whose process dies before it is up (here: the moment it is started) is
    lost before the first stage: the launcher says so and goes on, the coordinator starts
    without it after its start wait, and the others explore (before: a traceback from the
    launcher, or a coordinator waiting for it for ever)."""
    # the wait counts from the coordinator's start, before the agents are started: long
    # enough for agents 1 and 3 to be up on a loaded box
    run = _Run(tmp_path, "--start-wait", "12", world="paper-office")
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                victim = _agent_pid(run.proc.pid, 2)
                break
            except AssertionError:
                assert time.monotonic() < deadline, "agent 2 was never started"
                time.sleep(0.005)
        os.kill(victim, signal.SIGKILL)
        rc, out = run.finish()
    finally:
        run.close()
    assert "warning: agent-2 exited (-9) while starting; the team starts without it" in out
    log = (tmp_path / "run" / "logs" / "coordinator.log").read_text()
    assert "START without agent-2: not here 12 s after the coordinator started" in log
    assert "STAGE 1.1 reason=start members=1,3 " in log
    assert "status: complete" in run.lines and rc == 0, run.lines[-20:]
    assert "Traceback" not in out and "exited unexpectedly" not in out


def test_after_the_end_every_agent_leaves_on_its_own(tmp_path):
    """Agents leave by themselves once the coordinator has ended the run; some take half
    a second (an 8-robot office with `route`), and the launcher stopping them then made
    their exit a failed one (-2, SIGINT in their teardown) in the run's summary."""
    world = tmp_path / "office.json"
    subprocess.run(python_cmd("worldgen", "--rooms", "20", "--seed", "3", "--robots", "8",
                              "-o", str(world)), check=True, capture_output=True, timeout=60)
    run = _Run(tmp_path, "--planner", "route", "--no-record", world=str(world))
    try:
        rc, out = run.finish()
    finally:
        run.close()
    assert rc in (0, 3) and "status: " in out, out[-2000:]
    assert "exit codes:" not in out, out[-2000:]
