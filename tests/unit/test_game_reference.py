"""The stage game's one-pass options equal the one-action-at-a-time reference bit for
bit: bans, free moves (robots where an action ends) kept or not, both energy modes,
closed-door beliefs, failed edges, robots inside door discs, on walls and far outside
their sector."""

from __future__ import annotations

import math
import random

import pytest

from shared.core.game import StageGame
from shared.core.model import TRIES, Model
from shared.core.world import Point
from shared.core.worldfile import load_world
from shared.core.worldgen import generate
from tests import game_reference as ref

WORLDS = {"paper": lambda: load_world("paper-office"),
          "g9": lambda: generate(rooms=9, seed=2, robots=4, back_door=0.3),
          "g18": lambda: generate(rooms=18, seed=7, robots=6, door_radius=0.2),
          "g30": lambda: generate(rooms=30, seed=4, robots=8, symmetric=True)}


def _models(world, rng):
    yield Model(world)
    beliefs = {d.id: rng.choice([0.0, 1e-9, 0.2, 1.0]) for d in world.doors if rng.random() < 0.4}
    yield Model(world, beliefs=beliefs)
    m0 = Model(world)
    failures = {(m0.ids[i], m0.ids[j]): rng.choice([1, 2, TRIES])
                for i, j in m0.edges if rng.random() < 0.2}
    yield Model(world, beliefs=beliefs, failures=failures)


def _position(m, v, rng) -> Point:
    c, k = m.centres[v], rng.randrange(6)
    if k == 5:  # where one of its actions ends: a free move
        return ref.end_point(m, v, rng.choice(m.actions(v)), Point(c[0], c[1]))
    if k == 0:
        return Point(c[0], c[1])
    if k == 1 and m.doors:  # inside (or on the rim of) some door's disc
        d = rng.choice(m.doors)
        ang, r = rng.uniform(0, 2 * math.pi), rng.uniform(0, d.radius * 1.1)
        return Point(d.cx + r * math.cos(ang), d.cy + r * math.sin(ang))
    if k == 2:  # on a sector's wall, maybe beyond the ends of a shared one
        s = rng.choice(m.sectors)
        return Point(rng.choice([s.xmin, s.xmax, rng.uniform(s.xmin, s.xmax)]),
                     rng.choice([s.ymin, s.ymax]))
    if k == 3:
        return Point(c[0] + rng.uniform(-20, 20), c[1] + rng.uniform(-20, 20))
    return Point(c[0] + rng.uniform(-2, 2), c[1] + rng.uniform(-2, 2))


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_the_stage_game_builds_the_reference_options_bit_for_bit(name):
    rng = random.Random(name)
    world = WORLDS[name]()
    for m in _models(world, rng):
        goal = list(m.goal)
        for _ in range(40):
            k = rng.randint(1, 8)
            verts = [rng.randrange(m.n) for _ in range(k)]
            pos = [_position(m, v, rng) for v in verts]
            unexplored = frozenset(g for g in goal if rng.random() < rng.choice([0.0, 0.1, 0.5]))
            banned = [rng.choice([-1, -1, v, *m.succ[v]]) for v in verts]
            for mode in ("physical", "graph"):
                for free in ("useful", "all"):
                    game = StageGame(m, verts, pos, unexplored, mode, free, banned=banned)
                    want = ref.options(m, verts, pos, unexplored, mode, free, banned)
                    assert tuple(tuple(tuple(o) for o in row) for row in game.options) == want
                    assert game.cost_of == tuple(tuple(e + d for _, e, d, _ in r) for r in want)
                    assert game.claim_of == tuple(tuple(c for *_, c in r) for r in want)
                    assert game.wait_of == tuple(tuple(int(a.is_wait) for a, *_ in r)
                                                 for r in want)
