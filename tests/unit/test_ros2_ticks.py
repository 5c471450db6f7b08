"""The tick clock of real robots: a ROS stamp's team tick, and the agent's scan ticks."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from agent.ros2body import next_tick
from shared.wire.ros2 import TICK_HZ, stamp_tick

MS = 10**6  # ns


def test_a_stamp_is_the_tick_it_falls_in_at_twenty_hz():
    assert TICK_HZ == 20
    assert [stamp_tick(x) for x in (0, 49_999_999, 50_000_000, 99_999_999, 10**9)] == [0, 0, 1, 1, 20]
    # worldsim --ros2 stamps tick k at exactly k / 20 s: its own tick, with no rounding
    assert all(stamp_tick(round(k / 20 * 1e9)) == k for k in range(0, 200_000, 997))
    wall = 1_754_000_000 * 10**9 + 123 * MS  # a wall-clock stamp (2025)
    assert stamp_tick(wall) == 1_754_000_000 * 20 + 2


def test_scans_get_their_stamps_tick_a_second_one_in_a_tick_the_next_and_a_third_none():
    t0 = 5_000 * 10**9  # tick 100_000
    assert next_tick(-1, t0) == 100_000
    assert next_tick(100_000, t0 + 10 * MS) == 100_001  # the same tick again: one on
    assert next_tick(100_001, t0 + 20 * MS) is None  # a third in tick 100_000: no scan
    assert next_tick(100_001, t0 + 50 * MS) == 100_002  # tick 100_001's scan, one ahead
    assert next_tick(100_002, t0 + 200 * MS) == 100_004  # a gap: back on the stamps' clock
    assert next_tick(100_004, 3 * 50 * MS) == 3  # the clock went back (a restarted simulator)


@given(st.lists(st.integers(0, 120 * MS), min_size=1, max_size=200))
def test_scan_ticks_strictly_increase_and_stay_within_one_tick_of_their_stamps(gaps):
    prev, stamp, answered = -1, 10**12, 0
    for gap in gaps:  # any scanner rate, jitter included; stamps never go back
        stamp += gap
        tick = next_tick(prev, stamp)
        if tick is None:
            assert stamp_tick(stamp) == prev - 1
            continue
        assert tick > prev and 0 <= tick - stamp_tick(stamp) <= 1
        prev, answered = tick, answered + 1
    assert answered >= 1
