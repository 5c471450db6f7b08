"""The agent's freeze detector reports every freeze exactly once, however the beat
thread and the loop interleave when both wake after SIGCONT."""

from __future__ import annotations

import threading

from agent.node import _Watch


def _freeze(w: _Watch, seconds: float) -> None:
    with w._lock:  # what SIGSTOP does to the beat: it is `seconds` old when both wake
        w.beat -= seconds


def test_a_gap_is_reported_once_and_short_gaps_not_at_all():
    stop = threading.Event()
    try:
        w = _Watch(0.5, stop, period=0.01)
        assert w.frozen() == 0.0
        _freeze(w, 2.0)
        assert w.frozen() >= 2.0
        assert w.frozen() == 0.0
        _freeze(w, 0.2)  # load, not a freeze
        assert w.frozen() == 0.0
    finally:
        stop.set()


def test_no_freeze_is_lost_while_the_beat_thread_races_the_loop():
    stop = threading.Event()
    try:
        w = _Watch(0.5, stop, period=0.0)  # the beat thread spins: the worst interleaving
        missed = 0
        for _ in range(500):
            _freeze(w, 5.0)
            missed += w.frozen() < 5.0
            assert w.frozen() == 0.0  # and never twice
        assert missed == 0
    finally:
        stop.set()
