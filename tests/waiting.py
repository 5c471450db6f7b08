"""Wait for a condition with a deadline, instead of sleeping and then asserting."""

from __future__ import annotations

import time
from typing import Callable, TypeVar

__all__ = ["wait_until", "holds_for"]

T = TypeVar("T")


def wait_until(pred: Callable[[], T], timeout: float, what: str, interval: float = 0.02) -> T:
    """Poll `pred` until it returns something truthy and return it; TimeoutError naming
    `what` if the deadline passes first."""
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: not within {timeout} s")
        time.sleep(interval)


def holds_for(pred: Callable[[], bool], seconds: float, what: str, min_checks: int = 5,
              interval: float = 0.02) -> int:
    """Check `pred` repeatedly for `seconds` (at least `min_checks` times); AssertionError
    naming `what` at the first check where it does not hold. The number of checks made.

    For a negative property ("the clock does not move") there is no event to wait for;
    this states how long and how often it was observed."""
    deadline = time.monotonic() + seconds
    n = 0
    while n < min_checks or time.monotonic() < deadline:
        assert pred(), f"{what}: stopped holding after {n} checks"
        n += 1
        time.sleep(interval)
    return n
