"""The agents' replicas decide as they did before the light-agents change (issue 18):
every stage input, solution and parking-spot digest and the all-pairs table of the
golden runs (tests/golden.py, recorded on the commit before it) are the same, bit for bit."""

import json
from pathlib import Path

import pytest

from tests.golden import CASES, run_case

_GOLDEN = json.loads((Path(__file__).parent.parent / "data" / "golden_agents.json").read_text())


def test_golden_file_covers_every_case_with_distinct_stages():
    assert [(g["world"], g["planner"], g["cap"]) for g in _GOLDEN] == [tuple(c) for c in CASES]
    for g in _GOLDEN:
        assert len(g["stages"]) > 10
        assert len({s[1] for s in g["stages"]}) == len(g["stages"])  # every stage differs


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}")
def test_same_decisions_as_recorded(case):
    want = next(g for g in _GOLDEN if (g["world"], g["planner"], g["cap"]) == tuple(case))
    got = run_case(*case)
    assert got["status"] == want["status"]
    assert got["dist"] == want["dist"]
    for n, (a, b) in enumerate(zip(got["stages"], want["stages"]), 1):
        assert a == b, f"stage {n} differs"
    assert len(got["stages"]) == len(want["stages"])


def test_an_agent_parking_only_its_own_robot_gets_the_same_spot():
    from agent.parking import park_spots
    from shared.core.planners import Planner
    from tests.golden import world_of
    from shared.core.logsim import simulate

    world = world_of("gen-20-3-8")
    p = Planner(world, bodies=True)
    run = simulate(world, "event", p)
    moved = 0
    for rec in run.stages:
        acts = p.plan(rec.input).actions
        full = park_spots(p.model(), rec.input, acts)
        for r in full:
            assert park_spots(p.model(), rec.input, acts, only=r).get(r) == full[r]
        moved += sum(v is not None for v in full.values())
    assert moved > 0  # some waiting robots had to move to a spot
