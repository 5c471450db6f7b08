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
