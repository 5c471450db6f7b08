"""Process plumbing every nashteam role shares: stop signals and the readiness line."""

from __future__ import annotations

import signal
import sys
import threading

from shared.wire.supervise import READY

__all__ = ["stop_event", "announce_ready"]


def stop_event() -> threading.Event:
    """An Event set by SIGINT or SIGTERM; loops wait on it instead of sleeping.

    Also shortens the interpreter's thread switch interval: Zenoh hands samples over on
    its own Python threads, and the default 5 ms GIL hand-off dominated stage latency.
    """
    sys.setswitchinterval(0.0005)
    ev = threading.Event()

    def _handler(signum, frame):
        ev.set()

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return ev


def announce_ready(role: str, **info) -> None:
    """Print the READY line supervisors and tests wait for."""
    extra = " ".join(f"{k}={v}" for k, v in info.items())
    print(f"{READY} {role} {extra}".rstrip(), flush=True)
    sys.stdout.flush()
