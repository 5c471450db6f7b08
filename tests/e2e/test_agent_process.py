"""The agent process on its own: readiness, state queryable, clean shutdown."""

from __future__ import annotations

import signal
import time

import msgpack
import pytest

from shared.wire import keys
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_agent_answers_its_state_and_exits_cleanly_on_signal(sig):
    port, obs_port = free_ports(2)
    ep = f"tcp/127.0.0.1:{port}"
    with Supervisor() as sup, open_session(ZenohArgs(listen=(f"tcp/127.0.0.1:{obs_port}",),
                                                     connect=(ep,))) as obs:
        agent = sup.start("agent", python_cmd("agent", "--id", "2", "--world", "paper-office",
                                              "--listen", ep))
        agent.wait_ready(30)
        alive = []
        deadline = time.monotonic() + 10
        while not alive and time.monotonic() < deadline:
            alive = [str(r.ok.key_expr) for r in obs.liveliness().get(keys.all_alive("default"),
                                                                      timeout=1) if r.ok]
        assert alive == [keys.alive("default", "agent", 2)]
        replies = [r.ok for r in obs.get(keys.agent_state("default", 2), timeout=2) if r.ok]
        assert len(replies) == 1
        state = msgpack.unpackb(replies[0].payload.to_bytes())
        assert state["robot"] == 2 and state["stage"] == 0 and state["visited"] == []
        t0 = time.monotonic()
        agent.signal(sig)
        rc = agent.proc.wait(timeout=10)
        took = time.monotonic() - t0
        assert rc == 0
        assert took < 2.0, f"shutdown took {took:.2f} s"
        gone = [r for r in obs.liveliness().get(keys.all_alive("default"), timeout=1) if r.ok]
        assert gone == []


def test_agent_rejects_a_robot_the_world_does_not_have():
    import subprocess

    out = subprocess.run(python_cmd("agent", "--id", "9", "--world", "paper-office"),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert "robots 1, 2, 3" in out.stderr and "Traceback" not in out.stderr
