"""The verdicts of the process-level tests fail when the behaviour they name is broken.

Each process test (tests/faults, tests/e2e) runs real processes and then hands what it
measured to a check function. Here every check is given the facts a correct run
produces (it passes) and the facts a run with that behaviour broken would produce (it
must fail): a mutation test of the check without starting a process.
"""

from __future__ import annotations

import copy

import pytest

from shared.core.stage import StageInput
from shared.core.worldfile import load_world
from shared.wire.messages import Stage, encode
from tests.e2e.test_router import assert_complete
from tests.faults.test_bad_input import is_real_stage
from tests.faults.test_doors import check_door_closed_in_front
from tests.faults.test_processes import check_agent_hung

_DONE = {"status": "complete", "lost": 0, "visited": 12, "goal": 12, "monotonic": True,
         "stage_lines": [], "end": None}


def _fails(check, r) -> bool:
    try:
        check(r)
    except AssertionError:
        return True
    return False


# ---- door closed in front of a robot -----------------------------------------------

DOOR_OK = {**_DONE, "failed_line": "EVENT stage=1.2 robot=1 failed vertex=s4 door closed",
           "replan_sid": (1, 3), "replan_belief": 250_000,
           "beliefs": [1_000_000, 250_000]}


def test_door_check_passes_a_robot_that_saw_the_door():
    assert not _fails(check_door_closed_in_front, DOOR_OK)


@pytest.mark.parametrize("broken", [
    {"failed_line": "EVENT stage=1.2 robot=1 failed vertex=s4 timeout"},  # drove into it
    {"replan_belief": 1_000_000},  # the failure did not name the door
    {"beliefs": [1_000_000]},  # no belief ever dropped
    {"status": "stage-cap"},
])
def test_door_check_fails_when_the_robot_did_not_sense_the_door(broken):
    assert _fails(check_door_closed_in_front, {**DOOR_OK, **broken})


# ---- agent hung ------------------------------------------------------------------

HUNG_OK = {**_DONE, "detect_s": 1.2, "rejoin_s": 0.4, "leave_sid": (1, 5), "join_sid": (1, 7),
           "held_sid": (1, 4), "first_status_sid": (1, 7),
           "status_sids_after": [(1, 7), (1, 8)], "moving_cmds_on_stale": [],
           "stale_events": []}


def test_hung_check_passes_an_agent_that_came_back_on_a_new_stage():
    assert not _fails(check_agent_hung, HUNG_OK)


@pytest.mark.parametrize("broken", [
    {"first_status_sid": None, "status_sids_after": []},  # never heard of again
    {"first_status_sid": (1, 4), "status_sids_after": [(1, 4), (1, 7)]},  # acted on the old stage
    {"first_status_sid": (1, 6), "status_sids_after": [(1, 6)]},  # never in the join stage
    {"moving_cmds_on_stale": [(1, 4, 900)]},
    {"detect_s": 7.0},
])
def test_hung_check_fails_when_the_agent_misbehaves(broken):
    assert _fails(check_agent_hung, {**HUNG_OK, **broken})


# ---- a complete run's summary ----------------------------------------------------

SUMMARY_OK = {"status": "complete", "disagreements": [], "ignored_ids": {},
              "visited": [f"s{i}" for i in range(1, 13)]}


def test_summary_check_passes_a_clean_summary():
    assert_complete(SUMMARY_OK, goal=12)


@pytest.mark.parametrize("broken", [
    {"ignored_ids": {"99": 1}},  # an outsider's token was seen
    {"ignored_ids": []}, {"ignored_ids": None}, {"ignored_ids": 0},  # not what a summary holds
    {"disagreements": [{"kind": "solution"}]},
    {"visited": ["s1"]},
    {"status": "unreachable"},
])
def test_summary_check_fails_on_a_bad_summary(broken):
    with pytest.raises(AssertionError):
        assert_complete({**SUMMARY_OK, **broken}, goal=12)


def test_summary_check_needs_the_ignored_ids_field():
    s = copy.deepcopy(SUMMARY_OK)
    del s["ignored_ids"]
    with pytest.raises(KeyError):
        assert_complete(s)


# ---- what the bad-input test takes for a real stage --------------------------------

def _stage(sender="coordinator", epoch=None, stage=None, cut=0) -> bytes:
    si = StageInput.initial(load_world("paper-office"), epoch=3, stage=5)
    data = si.encode()
    data = data[:-cut] if cut else data
    return encode(Stage(sender, si.epoch if epoch is None else epoch,
                        si.stage if stage is None else stage, "done", data))


def test_a_real_stage_is_taken_and_every_forgery_is_not():
    assert is_real_stage(_stage())
    assert not is_real_stage(_stage(cut=3))  # truncated input
    assert not is_real_stage(_stage(epoch=99))  # a real input re-headed to a future epoch
    assert not is_real_stage(_stage(stage=6))
    assert not is_real_stage(_stage(sender="intruder"))
    assert not is_real_stage(b"\x00\xff garbage")


def test_the_old_stage_filter_let_a_forgery_through():
    """Mutation check: the filter this test had (`raw[-3:] != b""`, always true, next to
    an epoch bound) takes a real input re-headed to another stage of the same epoch."""
    def old(raw):
        from shared.wire.messages import decode
        try:
            m = decode(raw, Stage)
            StageInput.decode(m.input)
        except Exception:
            return False
        return m.sender == "coordinator" and m.epoch < 50 and raw[-3:] != b""

    forged = _stage(stage=6)
    assert old(forged) and not is_real_stage(forged)
