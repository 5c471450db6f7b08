"""Processes die, hang and come back: the team keeps working and loses nothing.

Every test runs real processes and real signals (see harness.py). Timings are measured
and printed (pytest -s shows them, docs/faults.md tabulates them), asserted only with
load-proof bounds."""

from __future__ import annotations

import pytest

from tests.faults import scenarios as sc

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]


def _complete(r: dict) -> None:
    assert r["status"] == "complete", r["end"]
    assert r["lost"] == 0 and r["visited"] == r["goal"]
    assert r["monotonic"], [(s.sid, s.visited) for s in r["stage_lines"]]


@pytest.mark.parametrize("moment", list(sc.MOMENTS))
def test_agent_killed_in_the_paper_office(tmp_path, moment):
    r = sc.agent_killed(tmp_path, "paper-office", sc.MOMENTS[moment])
    print(f"\nagent {r['victim']} killed at {moment}: leave stage {r['leave_sid']} "
          f"{r['detect_s'] * 1000:.0f} ms after SIGKILL")
    assert r["detect_s"] < 5.0  # the protocol's target is 1 s; measured ~10 ms
    _complete(r)
    assert r["after_leave"] and all(r["victim"] not in s.members for s in r["after_leave"])
    assert r["body_in_world"] and abs(r["body"]["vel"]) < 0.02 and not r["body"]["live"]


@pytest.mark.parametrize("moment", ["find-door", "after-first-finisher"])
def test_agent_killed_in_the_large_office(tmp_path, moment):
    r = sc.agent_killed(tmp_path, "office-large", sc.MOMENTS[moment])
    print(f"\noffice-large, agent {r['victim']} killed at {moment}: "
          f"{r['detect_s'] * 1000:.0f} ms to the leave stage")
    assert r["detect_s"] < 5.0
    _complete(r)
    assert r["body_in_world"] and abs(r["body"]["vel"]) < 0.02


def test_agent_hung_is_dropped_within_the_lease_and_rejoins_on_a_new_stage(tmp_path):
    r = sc.agent_hung(tmp_path, hang_s=2.5, lease_ms=1000)
    print(f"\nhang: dropped {r['detect_s'] * 1000:.0f} ms after SIGSTOP (lease 1000 ms), "
          f"rejoined {r['rejoin_s'] * 1000:.0f} ms after SIGCONT at {r['join_sid']}; "
          f"{r['stale_line']}")
    try:
        check_agent_hung(r)
    except AssertionError:
        print("TRACE (leave tick, then agent 2's messages and lines, s after SIGSTOP)",
              r["leave_tick"], *r["trace"], sep="\n")
        raise


def check_agent_hung(r: dict) -> None:
    """Dropped within the lease; after SIGCONT it publishes statuses again, the first for
    a stage newer than the one it held (it did not act on the pre-hang stage), and it
    takes part in the join stage; no moving command or event on a stale stage."""
    assert r["detect_s"] < 5.0  # within the lease (+ scheduling on a loaded box)
    assert r["leave_sid"] < r["join_sid"]
    assert r["status_sids_after"], "no status from the agent after SIGCONT"
    assert r["first_status_sid"] == r["status_sids_after"][0]
    assert r["first_status_sid"] > r["held_sid"], (r["first_status_sid"], r["held_sid"])
    assert any(sid >= r["join_sid"] for sid in r["status_sids_after"])
    assert r["moving_cmds_on_stale"] == [] and r["stale_events"] == []
    _complete(r)


def test_agent_restarted_with_the_same_id_rejoins_and_takes_part(tmp_path):
    r = sc.agent_restarted(tmp_path)
    print(f"\nrestart: leave {r['detect_s'] * 1000:.0f} ms after SIGKILL, join stage "
          f"{r['join_sid']} {r['rejoin_s']:.2f} s after the restart; {r['first_act']}")
    assert r["join_acts"], "the restarted agent did not plan the join stage"
    _complete(r)
    assert r["acted_after_join"], "the restarted agent reported no event"


@pytest.mark.parametrize("delete_log", [False, True], ids=["with-log", "log-deleted"])
def test_coordinator_killed_and_restarted_recovers_and_completes(tmp_path, delete_log):
    r = sc.coordinator_restarted(tmp_path, delete_log=delete_log)
    f, b = r["first"], r["before"]
    print(f"\ncoordinator restart ({'log deleted' if delete_log else 'log kept'}): first stage "
          f"{f.sid} reason={f.reason} {r['recover_s']:.2f} s after start; bodies at rest "
          f"{r['resting']}")
    assert f.reason == "restart" and f.epoch > b.epoch
    assert all(f.sid > held for held in r["held"].values())  # monotonic for every agent
    assert f.visited >= b.visited  # the union of the agents' visited sets
    assert all(abs(v) < 0.02 for v, _ in r["resting"].values())
    _complete(r)
    assert r["log_epochs"] == ([2] if delete_log else [1, 2])
    if not delete_log:  # the END line counts both coordinators' stages, as the log does
        assert r["end"].stages == r["stages"], (r["end"], r["stages"])


def test_worldsim_killed_and_restarted_restages_from_the_new_poses(tmp_path):
    r = sc.worldsim_restarted(tmp_path)
    f = r["first"]
    print(f"\nworldsim restart: restart stage {f.sid} {r['recover_s']:.2f} s after start; "
          f"{len(r['stale_lines'])} agents marked their stage stale")
    assert r["stages_while_down"] == 0
    assert f.visited >= r["before"].visited and f.sid > r["before"].sid
    assert len(r["stale_lines"]) == 3
    _complete(r)
