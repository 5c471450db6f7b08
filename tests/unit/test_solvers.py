"""The exact solver equals brute force, profile for profile, ties included.

Random small offices (shared.core.worldgen, 2-12 sectors) and the paper office, random team
states (robots at random vertices and points, random visited sets, random door beliefs),
both energy modes; constructed ties (robots stacked on one point, mirror-symmetric
offices, graph energy). Also: team solutions are Nash equilibria (12), selfish dynamics
end in one, and planning is deterministic over every bundled world.
"""

from __future__ import annotations

import itertools
import math
import random
from functools import lru_cache

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shared.core.game import StageGame, nash_violations
from shared.core.logsim import simulate
from shared.core.model import Model
from shared.core.planners import Planner
from shared.core import solvers
from shared.core.solvers import solve_brute, solve_selfish
from shared.core.stage import StageInput
from shared.core.world import Point, World
from shared.core.worldfile import bundled_worlds, load_world
from shared.core.worldgen import generate

MAX_PROFILES = 6000


def solve_exact(game):
    """The exact solver, checked to agree with itself when every competing group goes
    through the assignment (small groups are otherwise enumerated)."""
    prof = solvers.solve_exact(game)
    saved = solvers.SMALL_GROUP
    solvers.SMALL_GROUP = 0
    try:
        assert solvers.solve_exact(game) == prof, "assignment path disagrees with enumeration"
    finally:
        solvers.SMALL_GROUP = saved
    return prof


ENERGIES = ("physical", "graph")
BELIEF_VALUES = (0.05, 0.2, 0.3, 0.5, 0.9, 1.0)


@lru_cache(maxsize=None)
def _world(rooms: int, seed: int, symmetric: bool = False) -> World:
    if rooms == 0:
        return load_world("paper-office")
    return generate(rooms, seed, robots=0, symmetric=symmetric)


def _profiles(game: StageGame):
    return itertools.product(*(range(len(o)) for o in game.options))


def _n_profiles(game: StageGame) -> int:
    return math.prod(len(o) for o in game.options)


def _point_in(m: Model, v: int, fx: float, fy: float) -> Point:
    """A point inside vertex v: the sector rectangle, or the door disc (polar)."""
    if m.is_door(v):
        d = m.door_of(v)
        rho, phi = d.radius * fx, 2 * math.pi * fy
        return Point(d.cx + rho * math.cos(phi), d.cy + rho * math.sin(phi))
    s = m.sectors[v]
    return Point(s.xmin + (s.xmax - s.xmin) * fx, s.ymin + (s.ymax - s.ymin) * fy)


def _ties(game: StageGame) -> tuple[int, int]:
    """(profiles at the minimum team cost, profiles at the minimum (cost, waits))."""
    keys = [(game.team_cost(p), game.waits(p)) for p in _profiles(game)]
    best_cost = min(k[0] for k in keys)
    best_key = min(keys)
    return sum(1 for k in keys if k[0] == best_cost), sum(1 for k in keys if k == best_key)


@st.composite
def games(draw, rooms=st.integers(0, 7), max_robots: int = 5, energy=st.sampled_from(ENERGIES)):
    """A random stage game on a small office (rooms 0 = the paper office)."""
    r = draw(rooms)
    world = _world(r, draw(st.integers(0, 40)) if r else 0)
    beliefs = {}
    if draw(st.booleans()):
        beliefs = {d.id: draw(st.sampled_from(BELIEF_VALUES)) for d in world.doors}
    m = Model(world, beliefs)
    n = draw(st.integers(1, max_robots))
    verts, pos = [], []
    for _ in range(n):
        v = draw(st.integers(0, m.n - 1))
        fx, fy = draw(st.floats(0, 1)), draw(st.floats(0, 1))
        verts.append(v)
        pos.append(_point_in(m, v, fx, fy))
    goal = sorted(m.goal)
    visited = draw(st.lists(st.sampled_from(goal), unique=True, max_size=len(goal)))
    unexplored = frozenset(goal) - frozenset(visited)
    game = StageGame(m, verts, pos, unexplored, draw(energy))
    assume(_n_profiles(game) <= MAX_PROFILES)
    return game


@st.composite
def tied_games(draw):
    """Stage games built to tie: stacked robots, mirror-symmetric offices, graph energy."""
    kind = draw(st.sampled_from(["stacked", "mirror", "graph"]))
    if kind == "mirror":
        world = _world(2 * draw(st.integers(1, 3)), draw(st.integers(0, 5)), True)
    else:
        r = draw(st.integers(0, 6))
        world = _world(r, draw(st.integers(0, 40)) if r else 0)
    m = Model(world)
    goal = sorted(m.goal)
    corridors = [i for i, s in enumerate(m.sectors) if s.kind == "corridor"]
    if kind == "mirror":
        # robots at corridor-part centres, on the mirror axis; rooms unexplored
        parts = [i for i in corridors if m.sectors[i].xmin > 0.0]
        verts = draw(st.lists(st.sampled_from(parts), min_size=1, max_size=4))
        pos = [m.sectors[v].centre for v in verts]
        unexplored = frozenset(i for i in goal if m.sectors[i].kind == "room")
        if draw(st.booleans()):
            unexplored -= frozenset(draw(st.lists(st.sampled_from(sorted(unexplored)), max_size=2)))
        energy = draw(st.sampled_from(ENERGIES))
    else:
        v = draw(st.integers(0, m.n - 1))
        p = _point_in(m, v, draw(st.floats(0, 1)), draw(st.floats(0, 1)))
        k = draw(st.integers(2, 4))
        verts, pos = [v] * k, [p] * k
        for _ in range(draw(st.integers(0, 1))):
            w = draw(st.integers(0, m.n - 1))
            verts.append(w)
            pos.append(_point_in(m, w, draw(st.floats(0, 1)), draw(st.floats(0, 1))))
        visited = draw(st.lists(st.sampled_from(goal), unique=True, max_size=len(goal)))
        unexplored = frozenset(goal) - frozenset(visited)
        energy = "graph" if kind == "graph" else draw(st.sampled_from(ENERGIES))
    game = StageGame(m, verts, pos, unexplored, energy)
    assume(_n_profiles(game) <= MAX_PROFILES)
    return game


# ---- exact == brute ---------------------------------------------------------------


@settings(max_examples=300)
@given(games())
def test_exact_equals_brute_on_random_games(game):
    assert solve_exact(game) == solve_brute(game)


@settings(max_examples=200)
@given(tied_games())
def test_exact_equals_brute_on_constructed_ties(game):
    assert solve_exact(game) == solve_brute(game)


@settings(max_examples=150)
@given(games(energy=st.just("graph")))
def test_exact_equals_brute_in_graph_energy(game):
    assert solve_exact(game) == solve_brute(game)


def _tie_family(seed: int) -> StageGame | None:
    """A deterministic member of the tie families (for measuring how often ties occur)."""
    rng = random.Random(seed)
    kind = ("stacked", "mirror", "graph")[seed % 3]
    if kind == "mirror":
        world = _world(2 * rng.randint(1, 3), rng.randint(0, 5), True)
        m = Model(world)
        parts = [i for i, s in enumerate(m.sectors) if s.kind == "corridor" and s.xmin > 0.0]
        verts = [rng.choice(parts) for _ in range(rng.randint(1, 3))]
        game = StageGame(m, verts, [m.sectors[v].centre for v in verts],
                         frozenset(i for i in m.goal if m.sectors[i].kind == "room"),
                         rng.choice(ENERGIES))
    else:
        r = rng.randint(0, 6)
        m = Model(_world(r, rng.randint(0, 40) if r else 0))
        v = rng.randrange(m.n)
        p = _point_in(m, v, rng.random(), rng.random())
        k = rng.randint(2, 3)
        goal = sorted(m.goal)
        visited = rng.sample(goal, rng.randint(0, len(goal) - 1))
        game = StageGame(m, [v] * k, [p] * k, frozenset(goal) - frozenset(visited),
                         "graph" if kind == "graph" else rng.choice(ENERGIES))
    return game if _n_profiles(game) <= MAX_PROFILES else None


def test_constructed_tie_families_really_tie_and_solvers_agree():
    n = tied_cost = tied_key = 0
    for seed in range(150):
        game = _tie_family(seed)
        if game is None:
            continue
        n += 1
        a, b = _ties(game)
        tied_cost += a > 1
        tied_key += b > 1
        assert solve_exact(game) == solve_brute(game), seed
    assert n >= 100
    # more than one joint action at the minimum cost in most cases, and in many even at
    # the minimum (cost, waits), so the lexicographic tie-break decides
    assert tied_cost / n > 0.5, (tied_cost, n)
    assert tied_key / n > 0.3, (tied_key, n)


# ---- the comparison rule and equilibria -------------------------------------------


@settings(max_examples=150)
@given(games(max_robots=4))
def test_solution_is_the_minimum_of_the_comparison_key(game):
    best = min(_profiles(game), key=game.key)
    assert solve_brute(game) == best
    assert solve_exact(game) == best
    assert game.key(best) == min(game.key(p) for p in _profiles(game))


@settings(max_examples=150)
@given(games(max_robots=4))
def test_team_solution_is_a_nash_equilibrium(game):
    prof = solve_exact(game)
    assert nash_violations(game, prof, "team") == []


@settings(max_examples=150)
@given(games(max_robots=4))
def test_selfish_dynamics_end_in_a_selfish_nash_equilibrium(game):
    prof = solve_selfish(game)
    assert nash_violations(game, prof, "selfish") == []


def test_nash_checker_detects_a_non_equilibrium():
    """A checker that never complains proves nothing: all-Wait at stage 1 is beaten."""
    world = load_world("paper-office")
    _, game, _ = Planner(world).game(StageInput.initial(world))
    waits = tuple(len(o) - 1 for o in game.options)
    assert all(game.options[i][k].is_wait for i, k in enumerate(waits))
    assert nash_violations(game, waits, "team")
    assert nash_violations(game, waits, "selfish")


# ---- determinism over every bundled world -----------------------------------------


def _stages_of(world: World) -> list[StageInput]:
    """The initial stage and the mid-run stages of an event-mode run of the world."""
    return [rec.input for rec in simulate(world, "event", max_stages=12).stages]


@pytest.mark.parametrize("name", bundled_worlds())
def test_planning_is_deterministic_over_bundled_worlds(name):
    world = load_world(name)
    assert world.robots, name
    stages = _stages_of(world)
    assert len(stages) >= 2
    p1 = Planner(world)
    for st_ in stages:
        a, b = p1.plan(st_), p1.plan(st_)
        c = Planner(world).plan(StageInput.decode(st_.encode()))
        assert a.solution_digest == b.solution_digest == c.solution_digest
        assert a.actions == b.actions == c.actions
        if len(st_.members) <= 4:
            assert Planner(world, "brute").plan(st_).solution_digest == a.solution_digest
