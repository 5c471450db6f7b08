"""The model: eq. (2) weights, min-cost paths, localisation, operators and end points.

Hand values use the paper office (reconstruction): a = 3, door radius 0.5, clutter
c = (0.7, 0, 0.1, 0.6, 0, 0, 0, 0, 0.2, 0, 0.3, 0.2), D3,6 open with o = 0.2.
"""

from __future__ import annotations

import math

import networkx as nx
import pytest

from shared.core.actions import FD, GT, TD, WAIT, Action
from shared.core.model import INF, Model
from shared.core.quant import q
from shared.core.world import Point
from shared.core.worldfile import load_world
from shared.core.worldgen import generate
from tests import game_reference as ref

PAPER = load_world("paper-office")
M = Model(PAPER)
E3 = math.exp(-3.0)


def v(vid: str) -> int:
    return M.index[vid]


@pytest.mark.parametrize("src, dst, length, factor", [
    # S4 (9.25, 8.25) -> D3,4 (9.2, 6.5): (1 + c4)(1 + e^{-a o})
    ("s4", "d3-4", math.hypot(0.05, 1.75), 1.6 * (1 + E3)),
    # D3,4 -> S3 (8.25, 4.25): (1 / o)(1 + c3)
    ("d3-4", "s3", math.hypot(0.95, 2.25), 1.1),
    # S3 -> D3,6 (9.5, 2.0), o = 0.2: (1 + 0.1)(1 + e^{-0.6})
    ("s3", "d3-6", math.hypot(1.25, 2.25), 1.1 * (1 + math.exp(-0.6))),
    # D3,6 -> S6 (7.75, 1.0): (1 / 0.2)(1 + 0)
    ("d3-6", "s6", math.hypot(1.75, 1.0), 5.0),
    # S2 (4, 8.25) -> D1,2a (4, 6.5), no clutter, open
    ("s2", "d1-2a", 1.75, 1 + E3),
    # S1 (4, 4.25) -> D1,2a: c1 = 0.7
    ("s1", "d1-2a", 2.25, 1.7 * (1 + E3)),
    # corridor links S -> S': 1 + (c + c') / 2 = 1
    ("s7", "s8", math.hypot(1.5, 3.25), 1.0),
    ("s6", "s5", 5.0, 1.0),
    # D9,10 (11.3, 8) -> S10 (12.75, 7): (1 / 1)(1 + 0)
    ("d9-10", "s10", math.hypot(1.45, 1.0), 1.0),
    # S11 (12.75, 5) -> D11,12 (11.1, 4): 1.3 (1 + e^-3)
    ("s11", "d11-12", math.hypot(1.65, 1.0), 1.3 * (1 + E3)),
])
def test_eq2_weights_by_hand(src, dst, length, factor):
    e = M.edges[(v(src), v(dst))]
    assert e.factor == pytest.approx(factor, rel=1e-12)
    assert e.weight == q(length * factor)
    assert M.weight(v(src), v(dst)) == e.weight


def test_eq2_graph_has_exactly_the_edges_of_doors_and_links():
    expected = set()
    for d in PAPER.doors:
        for s in d.sectors:
            expected |= {(v(s), v(d.id)), (v(d.id), v(s))}
    for a, b in PAPER.links:
        expected |= {(v(a), v(b)), (v(b), v(a))}
    assert set(M.edges) == expected
    assert len(expected) == 4 * 13 + 2 * 3
    assert M.weight(v("s1"), v("s3")) is None  # no door, no link
    assert M.weight(v("d1-2a"), v("d1-2b")) is None  # no door-door edges


def test_beliefs_change_the_door_weights():
    m = Model(PAPER, {"d3-6": 1.0})
    assert m.edges[(v("d3-6"), v("s6"))].factor == pytest.approx(1.0)
    assert m.edges[(v("s3"), v("d3-6"))].factor == pytest.approx(1.1 * (1 + E3))
    assert m.edges[(v("s3"), v("d3-4"))] == M.edges[(v("s3"), v("d3-4"))]


def _independent_graph(world) -> nx.DiGraph:
    """Eq. (2) written out again from the world, for an independent path table."""
    g = nx.DiGraph()
    a = world.params.a
    sec = {s.id: s for s in world.sectors}
    for d in world.doors:
        for sid in d.sectors:
            s = sec[sid]
            L = math.hypot(s.centre.x - d.cx, s.centre.y - d.cy)
            g.add_edge(sid, d.id, w=q(L * (1 + s.clutter) * (1 + math.exp(-a * d.open_probability))))
            g.add_edge(d.id, sid, w=q(L * (1 / d.open_probability) * (1 + s.clutter)))
    for x, y in world.links:
        L = math.hypot(sec[x].centre.x - sec[y].centre.x, sec[x].centre.y - sec[y].centre.y)
        f = 1 + 0.5 * (sec[x].clutter + sec[y].clutter)
        g.add_edge(x, y, w=q(L * f))
        g.add_edge(y, x, w=q(L * f))
    return g


@pytest.mark.parametrize("world", [PAPER, generate(9, 4, robots=0), generate(30, 2, robots=0)],
                         ids=["paper", "gen9", "gen30"])
def test_all_pairs_table_equals_an_independent_dijkstra(world):
    m = Model(world)
    g = _independent_graph(world)
    ref = dict(nx.all_pairs_dijkstra_path_length(g, weight="w"))
    for i, a in enumerate(m.ids):
        for j, b in enumerate(m.ids):
            want = ref.get(a, {}).get(b, 0 if a == b else INF)
            assert int(m.dist[i, j]) == want, (a, b)


def test_dmin_is_the_cost_to_the_nearest_unexplored_sector():
    unexplored = frozenset({v("s1"), v("s5")})
    d = M.dmin(unexplored)
    assert d[v("s1")] == 0 and d[v("s5")] == 0
    assert d[v("d1-2a")] == M.weight(v("d1-2a"), v("s1"))
    assert d[v("s6")] == M.weight(v("s6"), v("s5"))
    for x in range(M.n):
        assert d[x] == min(M.dist[x, u] for u in unexplored)
    assert M.dmin(frozenset()) == (0,) * M.n


def test_dmin_answers_the_same_whatever_was_asked_before():
    """D_min values are kept per unexplored set (a stage asks for the ones the stage
    before did): any order of questions over many sets gives a fresh model's answers."""
    import random

    m = Model(generate(rooms=12, seed=2, robots=4))
    sectors = list(range(m.n_sectors))
    rng = random.Random(3)
    sets = [frozenset(rng.sample(sectors, rng.randint(1, 6))) for _ in range(9)]
    for _ in range(60):
        u = rng.choice(sets)
        rows = rng.sample(range(m.n), rng.randint(1, m.n))
        want = tuple(min((m.dist[x, g] for g in u if m.dist[x, g] != INF), default=INF)
                     for x in rows)
        assert m.dmin(u, rows) == want
        assert Model(m.world).dmin(u, rows) == want
    assert len(m._dmin_memos) <= 4


def test_dmin_is_inf_where_no_unexplored_sector_is_reachable():
    import json

    from shared.core.worldfile import parse_world
    from shared.core.worldgen import to_json

    doc = to_json(PAPER)
    doc["workspace"]["width"] = 20.0
    doc["sectors"].append({"id": "far", "rect": [16.0, 1.0, 19.0, 3.0]})
    m = Model(parse_world(json.dumps(doc)))
    d = m.dmin(frozenset({m.index["far"]}))
    assert d[m.index["far"]] == 0
    assert all(d[x] == INF for x in range(m.n) if x != m.index["far"])


def test_first_step_follows_a_min_cost_path():
    for src in range(M.n):
        for dst in range(M.n):
            step = M.first_step(src, dst)
            if src == dst:
                assert step is None
                continue
            assert M.weight(src, step) + M.dist[step, dst] == M.dist[src, dst]


# ---- localisation -----------------------------------------------------------------


def test_localise_door_disc_then_sector():
    assert M.localise(Point(9.2, 6.5)) == v("d3-4")  # door centre
    assert M.localise(Point(9.2, 6.5 + 0.5)) == v("d3-4")  # on the rim: inside (<= r)
    assert M.localise(Point(9.2, 6.5 + 0.51)) == v("s4")
    assert M.localise(Point(9.2, 6.5 - 0.51)) == v("s3")
    assert M.localise(Point(4.0, 4.25)) == v("s1")
    assert M.localise(Point(-1.0, 4.0)) is None


def test_localise_hysteresis_keeps_a_door_until_r_plus_margin():
    door = v("d3-4")
    just_out = Point(9.2, 6.5 - 0.55)  # beyond r = 0.5, within r + 0.1
    assert M.localise(just_out) == v("s3")
    assert M.localise(just_out, prev=door) == door
    assert M.localise(Point(9.2, 6.5 - 0.61), prev=door) == v("s3")
    # entering needs r itself, even coming from the sector
    assert M.localise(just_out, prev=v("s3")) == v("s3")
    assert M.localise(Point(9.2, 6.5 - 0.45), prev=v("s3")) == door
    m = Model(PAPER, hysteresis=0.0)
    assert m.localise(just_out, prev=door) == v("s3")


def test_localise_shared_boundary_stays_in_the_previous_sector():
    p = Point(10.5, 1.0)  # the wall between S6 and S5
    assert M.localise(p, prev=v("s6")) == v("s6")
    assert M.localise(p, prev=v("s5")) == v("s5")
    assert M.localise(p) == v("s5")  # no history: the first sector in file order


# ---- operators --------------------------------------------------------------------


def test_admissible_actions_in_canonical_order():
    # S2: FindDoor by door (vertex order: D1,2a, D1,2b, D2,3, D2,4, D2,8), then Wait
    assert M.actions(v("s2")) == (
        Action(FD, v("d1-2a")), Action(FD, v("d1-2b")), Action(FD, v("d2-3")),
        Action(FD, v("d2-4")), Action(FD, v("d2-8")), WAIT)
    # S7: FindDoor before GoTo, GoTo by sector
    assert M.actions(v("s7")) == (Action(FD, v("d1-7")), Action(GT, v("s6")),
                                  Action(GT, v("s8")), WAIT)
    # a door: TraverseDoor to either side (going back is allowed), by sector
    assert M.actions(v("d3-4")) == (Action(TD, v("s3")), Action(TD, v("s4")), WAIT)
    for x in range(M.n):
        acts = M.actions(x)
        assert acts[-1] == WAIT and WAIT not in acts[:-1]
        assert [a.rank_key for a in acts[:-1]] == sorted(a.rank_key for a in acts[:-1])
        for a in acts[:-1]:
            assert M.weight(x, a.target) is not None
            assert M.result(x, a) == a.target
        assert M.result(x, WAIT) == x


def test_labels_use_the_papers_notation():
    assert M.label(v("s4"), Action(FD, v("d3-4"))) == "FD(D3,4)"
    assert M.label(v("d1-2a"), Action(TD, v("s1"))) == "TD(D1,2 1,S1)"
    assert M.label(v("s8"), Action(GT, v("s7"))) == "GT(S7)"
    assert M.label(v("s8"), WAIT) == "W()"


def test_findDoor_ends_on_the_rim_toward_the_robot():
    p = Point(9.25, 8.25)
    e = M.end_point(v("s4"), Action(FD, v("d3-4")), p)
    L = math.hypot(0.05, 1.75)
    assert e == pytest.approx((9.2 + 0.5 * 0.05 / L, 6.5 + 0.5 * 1.75 / L), abs=1e-12)
    assert math.hypot(e[0] - 9.2, e[1] - 6.5) == pytest.approx(0.5)
    assert e == pytest.approx((9.214, 7.0), abs=1e-3)  # Table 1 trace, stage 2
    # already inside the disc: it stays put, at no cost
    inside = Point(9.3, 6.8)
    assert M.end_point(v("s4"), Action(FD, v("d3-4")), inside) == inside
    assert M.energy(v("s4"), Action(FD, v("d3-4")), inside) == 0


def test_traverseDoor_ends_at_the_exit_point_on_the_far_side():
    far = Point(0.0, 0.0)  # the start point does not matter
    assert M.end_point(v("d3-4"), Action(TD, v("s3")), far) == (9.2, 6.0)
    assert M.end_point(v("d3-4"), Action(TD, v("s4")), far) == (9.2, 7.0)
    assert M.end_point(v("d1-8"), Action(TD, v("s8")), far) == (1.5, 5.8)  # vertical wall
    assert M.end_point(v("d1-8"), Action(TD, v("s1")), far) == (2.5, 5.8)
    assert M.end_point(v("d5-12"), Action(TD, v("s12")), far) == (13.5, 2.5)


def test_goTo_ends_at_the_portal_clamped_from_the_wall_ends():
    # S8 -> S7 across y = 2, x in [0, 2]: clamp x into [0.5, 1.5]
    assert M.end_point(v("s8"), Action(GT, v("s7")), Point(1.5, 5.8)) == (1.5, 2.0)
    assert M.end_point(v("s8"), Action(GT, v("s7")), Point(0.1, 3.0)) == (0.5, 2.0)
    assert M.end_point(v("s8"), Action(GT, v("s7")), Point(1.0, 3.0)) == (1.0, 2.0)
    # S7 -> S6 across x = 5, y in [0, 2]
    assert M.end_point(v("s7"), Action(GT, v("s6")), Point(1.5, 2.0)) == (5.0, 1.5)
    assert M.end_point(v("s7"), Action(GT, v("s6")), Point(4.0, 0.1)) == (5.0, 0.5)
    # S6 -> S5 across x = 10.5
    assert M.end_point(v("s6"), Action(GT, v("s5")), Point(5.0, 1.5)) == (10.5, 1.5)


def test_energy_is_length_times_factor_or_the_graph_weight():
    p = Point(4.0, 8.25)
    a = Action(FD, v("d1-2a"))
    assert M.energy(v("s2"), a, p) == q(1.25 * (1 + E3))  # 1.75 minus the rim
    assert M.energy(v("s2"), a, p, "graph") == M.weight(v("s2"), v("d1-2a"))
    assert M.energy(v("s2"), WAIT, p) == 0 and M.energy(v("s2"), WAIT, p, "graph") == 0
    g = Action(GT, v("s7"))
    assert M.energy(v("s8"), g, Point(1.5, 5.8)) == q(3.8)


@pytest.mark.parametrize("world", [PAPER, generate(rooms=14, seed=3, robots=4),
                                   generate(rooms=25, seed=8, robots=6)], ids=["paper", "14", "25"])
def test_end_points_and_energies_are_the_formulas_bit_for_bit(world):
    """Every action from points all over (inside door discs, on walls, outside the
    sector): end_point is the formula's point exactly, and the stage game's one-pass
    `energies` is `energy` of each action, in both energy modes."""
    import random

    m, rng = Model(world), random.Random(5)
    for vtx in range(m.n):
        acts = m.actions(vtx)
        c = m.centres[vtx]
        for _ in range(25):
            p = Point(c[0] + rng.uniform(-3.0, 3.0), c[1] + rng.choice(
                [rng.uniform(-3.0, 3.0), rng.uniform(-0.2, 0.2), 0.0]))
            for a in acts:
                assert m.end_point(vtx, a, p) == ref.end_point(m, vtx, a, p)
            for mode in ("physical", "graph"):
                assert m.energies(vtx, p, mode) == [m.energy(vtx, a, p, mode) for a in acts]
                assert m.energies(vtx, p, mode) == [ref.energy(m, vtx, a, p, mode) for a in acts]
