"""A process of another protocol version refuses to join a running team with one line
(exit 2), instead of talking past its members; one of the same version joins."""

from __future__ import annotations

import subprocess
from contextlib import contextmanager

import pytest

from shared.wire import keys
from shared.wire.runtime import protocol_version
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session

pytestmark = pytest.mark.timeout(120)

TEAM = "protocheck"
ROLES = {"agent": ["agent", "--id", "1", "--world", "paper-office"],
         "worldsim": ["worldsim", "--world", "paper-office", "--lockstep"],
         "coordinator": ["coordinator", "--world", "paper-office", "--robots", "1"]}


@contextmanager
def _member(port: int, version: str):
    """A session on `port` that holds a member's protocol token of `version`."""
    with open_session(ZenohArgs(team=TEAM, listen=(f"tcp/127.0.0.1:{port}",))) as session:
        token = session.liveliness().declare_token(keys.protocol(TEAM, version, "coordinator"))
        yield
        token.undeclare()


@pytest.mark.parametrize("role", list(ROLES))
def test_another_protocol_version_refuses_to_join_with_one_line(tmp_path, role):
    port, own = free_ports(2)
    with _member(port, "s99a1"):
        args = [*ROLES[role], "--team", TEAM, "--connect", f"tcp/127.0.0.1:{port}",
                "--listen", f"tcp/127.0.0.1:{own}"]
        if role == "coordinator":
            args += ["--log", str(tmp_path / "stages.log")]
        p = subprocess.run(python_cmd(*args), capture_output=True, text=True, timeout=30)
    err = [ln for ln in p.stderr.splitlines() if ln.strip() and "Location" not in ln]
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert len(err) == 1 and "refusing to join" in err[0] and "s99a1" in err[0], err
    assert protocol_version() in err[0] and "Traceback" not in p.stderr
    assert "READY" not in p.stdout


def test_the_same_version_joins(tmp_path):
    port, own = free_ports(2)
    with _member(port, protocol_version()), Supervisor(log_dir=tmp_path) as sup:
        child = sup.start("agent", python_cmd(*ROLES["agent"], "--team", TEAM, "--connect",
                                              f"tcp/127.0.0.1:{port}", "--listen",
                                              f"tcp/127.0.0.1:{own}"))
        child.wait_ready(30)
