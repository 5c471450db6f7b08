"""The logical simulator explores every reachable goal, never loops, names what it cannot reach."""

from __future__ import annotations

import json

import pytest

from shared.core.actions import WAIT
from shared.core.logsim import simulate
from shared.core.model import Model
from shared.core.planners import Planner
from shared.core.world import World
from shared.core.worldfile import load_world, parse_world
from shared.core.worldgen import generate, to_json

MODES = ("sync", "event")
PAPER = load_world("paper-office")

# several start configurations per team size (sector ids of the paper office)
START_SETS = {
    1: [("s4",), ("s9",), ("s2",), ("s5",), ("s1",)],
    2: [("s4", "s9"), ("s2", "s12"), ("s8", "s5"), ("s1", "s3")],
    3: [("s4", "s9", "s2"), ("s5", "s6", "s7"), ("s1", "s10", "s3"), ("s12", "s11", "s2")],
    4: [("s4", "s9", "s2", "s5"), ("s1", "s3", "s8", "s12"), ("s6", "s7", "s10", "s11")],
}


def _starts(world: World, sectors: tuple[str, ...]) -> dict:
    return {i + 1: (s, world.sector(s).centre) for i, s in enumerate(sectors)}


def _check_complete(run, world: World) -> None:
    assert run.status == "complete", (run.world, run.mode, run.status, run.unreachable)
    assert set(run.visited) >= set(world.goal)
    assert run.unreachable == ()
    # the last stage record already holds every goal sector (no stage at all when the
    # robots start in every goal sector)
    if run.stages:
        assert set(run.stages[-1].visited) >= set(world.goal)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("k", sorted(START_SETS))
def test_paper_office_completes_from_several_starts(mode, k):
    for sectors in START_SETS[k]:
        run = simulate(PAPER, mode, starts=_starts(PAPER, sectors))
        assert run.robots == tuple(range(1, k + 1))
        _check_complete(run, PAPER)
        assert run.status != "stage-cap"


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("energy", ["physical", "graph"])
@pytest.mark.parametrize("game", ["team", "selfish"])
def test_paper_office_completes_in_every_cost_reading(mode, energy, game):
    _check_complete(simulate(PAPER, mode, energy=energy, game=game), PAPER)


@pytest.mark.parametrize("mode", MODES)
def test_generated_offices_complete(mode):
    sizes, stages = [], []
    for seed in range(24):
        world = generate(2 + seed % 15, seed, robots=1 + seed % 4, same_sector=seed % 5 == 0)
        sizes.append(len(world.sectors))
        for energy in ("physical", "graph"):
            run = simulate(world, mode, energy=energy)
            _check_complete(run, world)
            stages.append(len(run.stages))
            # no sector claimed twice in one stage by the stall breaker: it moves one robot
            for st in run.stages:
                if st.status == "stall":
                    assert sum(lab != "W()" for lab in st.labels) == 1
    assert min(sizes) <= 5 and max(sizes) >= 20
    assert sum(n >= 5 for n in stages) >= 0.8 * len(stages)  # real explorations


def _with_island(world: World) -> World:
    """The world plus one room far east that touches nothing: no door, no link."""
    doc = to_json(world)
    w = doc["workspace"]["width"]
    doc["workspace"]["width"] = w + 6.0
    doc["sectors"].append({"id": "island", "name": "ISLAND", "kind": "room",
                           "rect": [w + 2.0, 0.5, w + 5.0, 3.0], "clutter": 0.0})
    return parse_world(json.dumps(doc), "island-world")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("base", ["paper", "generated"])
def test_unreachable_goal_sector_is_named(mode, base):
    world = _with_island(PAPER if base == "paper" else generate(5, 3, robots=2))
    run = simulate(world, mode)
    assert run.status == "unreachable"
    assert run.unreachable == ("island",)
    # everything else was explored first
    assert set(run.visited) == set(world.goal) - {"island"}


def test_a_robot_in_the_island_alone_cannot_reach_the_rest():
    world = _with_island(PAPER)
    run = simulate(world, "sync", starts={1: ("island", world.sector("island").centre)})
    assert run.status == "unreachable"
    assert set(run.unreachable) == set(world.goal) - {"island"}
    assert run.stages == []


def test_two_robots_need_the_stall_breaker_after_stage_6_and_complete():
    run = simulate(PAPER, "sync", robots=(1, 2))
    _check_complete(run, PAPER)
    stalls = [st.n for st in run.stages if st.status == "stall"]
    assert stalls and stalls[0] == 7
    assert all(st.status == "ok" for st in run.stages[:6])
    # the stall stage moves exactly one robot, toward an unexplored sector
    st = run.stages[6]
    m = Model(PAPER)
    unexplored = frozenset(m.index[s] for s in PAPER.goal) - {m.index[v] for v in run.stages[5].visited}
    d = m.dmin(unexplored)
    movers = [i for i, lab in enumerate(st.labels) if lab != "W()"]
    assert len(movers) == 1
    before = m.index[st.vertices[movers[0]]]
    after = m.index[run.stages[7].vertices[movers[0]]]
    assert 0 <= d[after] < d[before]


def test_two_robots_from_s4_and_s9_need_the_stall_breaker_in_event_mode():
    run = simulate(PAPER, "event", starts=_starts(PAPER, ("s4", "s9")))
    _check_complete(run, PAPER)
    assert any(st.status == "stall" for st in run.stages)


def test_without_the_stall_breaker_two_robots_wait_forever(monkeypatch):
    """The breaker is needed: with it disabled the run hits the stage cap."""
    monkeypatch.setattr(Planner, "_stall_break", lambda self, m, verts, u: tuple(WAIT for _ in verts))
    run = simulate(PAPER, "sync", robots=(1, 2), max_stages=40)
    assert run.status == "stage-cap"
    assert all(lab == "W()" for st in run.stages[6:] for lab in st.labels)


@pytest.mark.parametrize("mode", MODES)
def test_runs_are_reproducible(mode):
    world = generate(9, 11, robots=3)
    a, b = simulate(world, mode), simulate(world, mode, Planner(world, "exact"))
    assert [s.labels for s in a.stages] == [s.labels for s in b.stages]
    assert a.makespan == b.makespan


@pytest.mark.parametrize("seed", [11, 18])
def test_no_hopping_across_a_portal_forever(seed):
    """Regression: a robot standing on the portal it just crossed had a free zero-length
    GoTo back; with equal D_min on both sides it tied with Wait, the fewest-Waits rule
    took it, and event mode hopped across that wall until the stage cap."""
    w = generate(16, seed, robots=8, same_sector=False, back_door=0.2)
    for n in range(1, 9):
        run = simulate(w, "event", robots=tuple(r.id for r in w.robots[:n]))
        assert run.status == "complete", (seed, n, run.status, len(run.stages))


@pytest.mark.parametrize("seed,n", [(11, 2), (18, 5)])
def test_the_hop_comes_back_when_every_free_move_is_admitted(monkeypatch, seed, n):
    """Mutation check of the regression above: with the paper's preconditions taken
    literally (`free_moves="all"`: a zero-length GoTo back across the portal is kept even
    when it gets the robot no closer), the same runs hop until the stage cap."""
    import functools

    from shared.core import game
    from shared.core.planners import replica

    monkeypatch.setattr(replica, "StageGame", functools.partial(game.StageGame, free_moves="all"))
    w = generate(16, seed, robots=8, same_sector=False, back_door=0.2)
    run = simulate(w, "event", robots=tuple(r.id for r in w.robots[:n]))
    assert run.status == "stage-cap"
    # the cap was hit by zero-length stages: the clock stopped while stages went on
    tail = run.stages[-20:]
    assert len({st.time for st in tail}) == 1
