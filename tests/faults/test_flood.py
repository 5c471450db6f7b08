"""A flood of samples neither blocks a process nor goes uncounted: worldsim's and the
coordinator's inboxes are bounded (drop-oldest, counted), so every flooded sample is
either dropped for what it is or counted as an overflow, and the process still answers.
(A zenoh FifoChannel, used before, blocks Zenoh's own threads when full; a RingChannel
drops without counting.)"""

from __future__ import annotations

import threading

import pytest
import zenoh

from shared.wire import keys
from shared.wire.messages import Cmd, Control, encode
from tests.faults.harness import Team

pytestmark = pytest.mark.timeout(120)

N = 5000


def _count(drops: dict, *names: str) -> int:
    return sum(v for k, v in drops.items() if k in names)


def _flood(team: Team, key: str, payload: bytes, kind: str, n: int = N) -> dict:
    """Put n unsigned samples on key; worldsim's state once it counted them all."""
    seen = [0]
    lock = threading.Lock()

    def probe(_s):
        with lock:
            seen[0] += 1

    team.subscribe(key, probe)
    for _ in range(n):  # blocking: a burst our own Zenoh drops never reaches worldsim
        team.put(key, payload, sign=False, congestion_control=zenoh.CongestionControl.BLOCK)
    team.wait_for(lambda: seen[0] >= n, 20, f"the probe to see every flooded {kind}")
    names = (f"{kind}:auth", f"inbox_overflow:{kind}")
    ws = team.wait_for(lambda: (lambda st: st if _count(st["drops"], *names) >= n else None)(
        team.world_state()), 20, f"worldsim to count the {kind} flood")
    print(f"\n{n} forged {kind}s: worldsim drops {ws['drops']}")
    assert _count(ws["drops"], *names) == n
    return ws


def test_a_control_and_cmd_flood_is_counted_and_worldsim_still_answers(tmp_path):
    with Team(tmp_path) as team:
        team.start(agents=False)
        ws = _flood(team, keys.control(team.team, "pause"),
                    encode(Control(sender="outsider", verb="pause")), "control")
        assert not ws["paused"]
        _flood(team, keys.cmd(team.team, 1), encode(Cmd("1", 1, 0, 1.0, 0.0, 1, 1)), "cmd")
        assert team.alive("worldsim") and team.coordinator_state() is not None
