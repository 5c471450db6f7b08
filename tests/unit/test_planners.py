"""Every planner completes generated offices; none beats `optimal`; lookahead-1 is the game."""

from __future__ import annotations

import dataclasses

import pytest

from shared.core.logsim import simulate
from shared.core.planners import Planner, PlanError
from shared.core.planners import PLANNERS, canonical, parse_planner
from shared.core.planners.horizon import Lookahead
from shared.core.planners.optimal import optimal_makespan
from shared.core.stage import StageInput
from shared.core.worldfile import load_world
from shared.core.worldgen import generate

SEEDS = range(12)
PAPER = load_world("paper-office")


def _world(seed: int, same: bool):
    return generate(2 + seed % 4, seed, robots=1 + seed % 4, same_sector=same, back_door=0.3)


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("same", [False, True], ids=["spread", "together"])
def test_every_planner_completes_generated_offices(planner, same):
    for seed in SEEDS:
        world = _world(seed, same)
        run = simulate(world, "event", planner=planner)
        assert run.status == "complete", (planner, seed, same, run.status)
        assert set(run.visited) >= set(world.goal)


@pytest.mark.parametrize("planner", [p for p in PLANNERS if p != "optimal"])
def test_planners_complete_in_sync_mode_and_larger_offices(planner):
    for seed in range(3):
        world = generate(12, seed, robots=4, same_sector=seed % 2 == 0, back_door=0.2)
        for mode in ("sync", "event"):
            assert simulate(world, mode, planner=planner).status == "complete"


def _optimum(world, ids):
    m = Planner(world).model()
    starts = [r for r in world.robots if r.id in ids]
    verts = [m.index[r.sector] for r in starts]
    return optimal_makespan(m, verts, [r.position for r in starts], frozenset(m.goal) - set(verts))


@pytest.mark.parametrize("same", [False, True], ids=["spread", "together"])
def test_no_planner_beats_optimal(same):
    checked = 0
    for seed in SEEDS:
        world = _world(seed, same)
        ids = tuple(r.id for r in world.robots)
        best = _optimum(world, ids)
        for planner in PLANNERS:
            run = simulate(world, "event", planner=planner)
            # 1 um per stage of slack: stage inputs carry positions in micrometres
            assert run.makespan >= best - 1e-6 * (len(run.stages) + 1), (planner, seed)
            if planner == "optimal":
                assert run.makespan == pytest.approx(best, abs=1e-4)
        checked += 1
    assert checked == len(SEEDS)


def test_optimal_is_a_real_minimum_on_the_paper_office():
    """Below every planner, and strictly below the paper's game on the paper scenario."""
    best = _optimum(PAPER, (1, 2, 3))
    times = {p: simulate(PAPER, "event", planner=p).makespan for p in PLANNERS}
    assert times["optimal"] == pytest.approx(best, abs=1e-4)
    assert all(t >= best - 1e-4 for t in times.values())
    assert times["game"] > best * 1.2


def test_optimal_refuses_large_worlds():
    world = generate(30, 1, robots=2)
    with pytest.raises(PlanError, match="optimal"):
        Planner(world).plan(StageInput.initial(world, planner="optimal"))


@pytest.mark.parametrize("mode", ["sync", "event"])
@pytest.mark.parametrize("world", [PAPER, generate(9, 4, robots=3), generate(6, 2, robots=4, same_sector=True)],
                         ids=["paper", "gen9", "gen6-together"])
def test_lookahead_1_equals_game_stage_by_stage(mode, world):
    game = simulate(world, mode)
    look = simulate(world, mode, planner="lookahead-1")
    assert canonical("lookahead-1") == "game"
    assert [dataclasses.astuple(s) for s in look.stages] == [dataclasses.astuple(s) for s in game.stages]
    # the H = 1 search itself (not the name) returns the game's plan on every stage input
    planner = Planner(world)
    for rec in game.stages:
        st = rec.input
        ref = planner.plan(st)
        m, g, _ = planner.game(st)
        if g is None or ref.status != "ok":
            continue
        value, prof = Lookahead(m, st.energy).root(g, 1)
        assert g.actions(prof) == ref.actions and value == ref.cost
        one = planner.plan(dataclasses.replace(st, planner="lookahead-1"))
        assert one.labels == ref.labels and one.cost == ref.cost and one.status == ref.status


# Stage 1 of the paper office planned by the game planner: its input digest and its
# solution digest. Replicas compare these across machines and versions, so a change is a
# change of the wire protocol, not a refactoring.
PAPER_STAGE1_DIGESTS = ("2dcb77ca063082d7a29ef17acbe009e18189454bddd3a169b5200cbd1e78a834",
                        "a2919a40614255a3f04518c61be1f538a5b11fa65a0b7c7567be994109ac0172")


def _planner_field_problems() -> list[str]:
    st = StageInput.initial(PAPER)
    problems = []
    if st.planner != "game":
        problems.append(f"default planner field {st.planner!r}")
    a = Planner(PAPER).plan(st)
    if (st.digest(), a.solution_digest) != PAPER_STAGE1_DIGESTS:
        problems.append(f"game planner digests changed: {(st.digest(), a.solution_digest)}")
    b = Planner(PAPER).plan(dataclasses.replace(st, planner="greedy"))
    if b.stage.digest() == st.digest() or b.solution_digest == a.solution_digest:
        problems.append("the planner field is not part of the digests")
    return problems


def test_game_planner_digests_unchanged_by_the_planner_field():
    """The game planner's stage input and solution digests are the pinned ones, and the
    planner field is part of both (another planner's stage has other digests, even where
    it chooses the same actions)."""
    assert _planner_field_problems() == []


def test_the_planner_field_check_fails_when_the_field_leaves_the_encoding(monkeypatch):
    """Mutation check: an encoding without the planner field changes the game planner's
    digests and makes a greedy stage look like a game stage."""
    monkeypatch.setattr(StageInput, "astuple", lambda self: [
        1, self.team, self.epoch, self.stage, self.world,
        [[m.robot, m.vertex, m.x_um, m.y_um] for m in self.members],
        list(self.visited), list(self.goal), [list(b) for b in self.beliefs],
        self.game, self.energy])
    problems = _planner_field_problems()
    assert any("digests changed" in p for p in problems)
    assert any("not part of" in p for p in problems)


@pytest.mark.parametrize("planner", PLANNERS)
def test_planners_are_deterministic_replicas(planner):
    world = generate(5, 7, robots=3, back_door=0.3)
    a = simulate(world, "event", planner=planner)
    b = simulate(world, "event", Planner(world), name=planner)
    assert [s.labels for s in a.stages] == [s.labels for s in b.stages]
    assert a.makespan == b.makespan


def test_planner_names():
    assert parse_planner("lookahead") == ("lookahead", 2)
    assert parse_planner("lookahead-3") == ("lookahead", 3)
    for bad in ("lookahead-0", "lookahead-03", "nope", "lookahead-9"):
        with pytest.raises(ValueError):
            parse_planner(bad)
    with pytest.raises(PlanError):
        Planner(PAPER).plan(StageInput.initial(PAPER, planner="nope"))
