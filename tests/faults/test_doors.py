"""Doors closed at run time: the operator fails, the belief drops, the team replans or
reports what became unreachable."""

from __future__ import annotations

import pytest

from tests.faults import scenarios as sc

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]


def check_door_closed_in_front(r: dict) -> None:
    """Robot 1's FindDoor(D3,4) fails because it saw the door closed (not by a timeout:
    a robot that drives into a closed door until its progress times out has not sensed
    it), the stage planned right after that failure already has D3,4's belief dropped
    (o := o / 4, so the failure named the door), and the team completes."""
    assert "failed" in r["failed_line"] and "door closed" in r["failed_line"], r["failed_line"]
    assert r["replan_belief"] == 250_000, r["replan_belief"]
    assert r["beliefs"][:2] == [1_000_000, 250_000]  # o := o / 4
    assert r["status"] == "complete" and r["lost"] == 0 and r["monotonic"]


def test_door_closed_in_front_of_a_robot_fails_its_operator_and_the_team_replans(tmp_path):
    r = sc.door_closed_in_front(tmp_path)
    print(f"\n{r['failed_line']}; beliefs of d3-4 (ppm): {r['beliefs']}")
    check_door_closed_in_front(r)


def test_doors_closed_around_a_room_end_the_run_as_unreachable_naming_it(tmp_path):
    r = sc.doors_make_unreachable(tmp_path)
    print(f"\nunreachable: {r['unreachable']}; beliefs {r['beliefs']}; {len(r['fails'])} failures")
    assert r["status"] == "unreachable" and r["unreachable"] == ("r1",)
    # o := o/4 per failure naming the door, 0 once below 0.01; the last drop is to 0
    for seq in r["beliefs"].values():
        assert all(b == a // 4 or (b == 0 and a / 4 < 10_000) for a, b in zip(seq, seq[1:]))
    assert any(seq[-1] == 0 for seq in r["beliefs"].values())
    assert r["monotonic"]
