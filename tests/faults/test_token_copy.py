"""A copied liveliness token keeps no dead member in the team (shared.wire.auth.Presence).

An outsider on the loopback reads a live member's token key (as any peer can) and declares
the same key: Zenoh aggregates tokens on one key, so when the member dies its watchers see
no DELETE. Membership also needs the member's beats, which the copy cannot make and whose
replays are counted: the dead member goes silent one beat lease after its last beat."""

from __future__ import annotations

import json
import threading
import time

import pytest

from shared.wire import keys
from shared.wire.runtime import beat_lease
from tests.faults.harness import Team

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]

LEASE = beat_lease(None)


def _copy_token(team: Team, role: str, ident: int | None = None):
    """Declare, from the observer's session, a copy of the member's live token key."""
    want = keys.alive(team.team, role, ident)
    found = [str(r.ok.key_expr) for r in team.session.liveliness().get(
        keys.all_alive(team.team), timeout=3.0) if r.ok]
    key = next(k for k in found if k.startswith(want + "/"))
    return team.session.liveliness().declare_token(key)


def _drops(team: Team, name: str) -> dict:
    line = team.wait_for(lambda: next((ln for ln in list(team.lines) if ln.name == name
                                       and ln.text.startswith("DROPS ")), None),
                         30, f"{name}'s DROPS line")
    return json.loads(line.text.split(" ", 2)[2])


def test_an_agent_killed_behind_a_copy_of_its_token_leaves_and_its_replayed_beats_count(tmp_path):
    with Team(tmp_path, agent_args=()) as team:
        team.start()
        # hold the world's clock: on an idle box the paper run ends ~1.5 s after the agents'
        # READY, and agent 2 must die in it, behind a copy that has reached everyone
        team.clock("pause")
        team.wait_for(lambda: team.world_state()["paused"], 10, "the world paused")
        copy = _copy_token(team, "agent", 2)
        beats: list[tuple[bytes, bytes | None]] = []
        lock = threading.Lock()

        def keep(s) -> None:
            with lock:
                beats.append((s.payload.to_bytes(),
                              None if s.attachment is None else s.attachment.to_bytes()))

        team.subscribe(keys.beat(team.team, "agent", 2), keep)
        team.wait_for(lambda: len(beats) >= 3, 10, "three beats of agent 2")
        t_kill = team.kill("agent", 2)
        assert not any(ln.text.startswith("END") for ln in list(team.lines)), "ended first"
        with lock:
            old = list(beats)
        for payload, att in old:  # the outsider replays every beat it saw
            team.session.put(keys.beat(team.team, "agent", 2), payload, attachment=att)
        team.clock("resume")
        silent = team.wait_line("coordinator", None, lambda t: t.startswith("SILENT agent-2"),
                                LEASE + 10)
        took = silent.t - t_kill
        end = team.wait_end(120)
        print(f"\nagent 2 killed behind a copied token: SILENT after {took:.1f} s "
              f"(beat lease {LEASE:.1f} s), {len(old)} beats replayed; END {end.status}")
        assert took <= LEASE + 3.0
        assert end.status == "complete"
        stages = [s for s in team.stages() if s.t > silent.t]
        assert stages and all(2 not in s.members for s in stages)
        assert _drops(team, "coordinator").get("beat_replayed") == len(old)
        copy.undeclare()


def test_a_coordinator_killed_behind_a_copy_of_its_token_stops_the_robots_until_it_is_back(
        tmp_path):
    with Team(tmp_path, agent_args=()) as team:
        team.start()
        copy = _copy_token(team, "coordinator")
        team.wait_stage(lambda s: s.stage >= 3, timeout=60)
        t_kill = team.kill("coordinator")
        lines = [team.wait_line("agent", r, lambda t: t.startswith("SILENT coordinator"),
                                LEASE + 10) for r in team.robot_ids]
        took = max(ln.t for ln in lines) - t_kill
        time.sleep(1.0)  # every agent answers its scans with zero velocity meanwhile
        still = [r["vel"] for r in team.world_state()["robots"]]
        team.restart("coordinator")
        end = team.wait_end(120)
        print(f"\ncoordinator killed behind a copied token: every agent SILENT within "
              f"{took:.1f} s (beat lease {LEASE:.1f} s); speeds then {still}; END {end.status}")
        assert took <= LEASE + 3.0
        assert all(abs(v) < 1e-3 for v in still)
        assert end.status == "complete"
        copy.undeclare()
