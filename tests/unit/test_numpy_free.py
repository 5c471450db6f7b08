"""The agent's pure-Python geometry and path tables return exactly what the numpy code they
replaced returned (issue 18: no numpy in an agent), kept in tests/numpy_reference.py:
the all-pairs table and D_min, point/segment distances, the ray cast, the waypoint
search, the waypoint candidates and obstacles, parking spots, and whole controllers'
command sequences. Equal means ==, float for float."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.behaviours import RAY_ANGLES
from agent.controller import (_DOOR_LINE, Controller, _Candidates, _lattice, _Obstacles,
                              _pt_seg, _Rays, map_walls, plan_path, seg_dist)
from agent.parking import _choose, _clear, park_spots
from shared.core.logsim import simulate
from shared.core.model import Model, PathTable
from shared.core.planners import DONE, UNREACHABLE, Planner
from shared.core.world import Point
from shared.core.worldfile import load_world
from shared.core.worldgen import generate
from tests import numpy_reference as ref

pytestmark = pytest.mark.timeout(300)

OFFICES = [(6, 1, 3), (12, 2, 6), (20, 3, 8), (40, 1, 8)]


def _office(rooms, seed, robots):
    return generate(rooms=rooms, seed=seed, robots=robots)


# ---- the all-pairs table and D_min ---------------------------------------------------

@st.composite
def _graphs(draw):
    """Random digraphs, and office-like ones (sectors, doors of two edges each way)."""
    if draw(st.booleans()):
        n = draw(st.integers(1, 14))
        pairs = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))
        return n, draw(st.dictionaries(pairs, st.integers(0, 10**12), max_size=3 * n))
    ns, nd = draw(st.integers(1, 8)), draw(st.integers(0, 8))
    w = st.integers(0, 10**12)
    edges = {}
    for d in range(ns, ns + nd):
        a, b = draw(st.integers(0, ns - 1)), draw(st.integers(0, ns - 1))
        for s in {a, b}:
            edges[(s, d)] = draw(w)
            if draw(st.booleans()):  # a door believed closed has no way out
                edges[(d, s)] = draw(w)
    for _ in range(draw(st.integers(0, ns))):
        a, b = draw(st.integers(0, ns - 1)), draw(st.integers(0, ns - 1))
        edges[(a, b)] = edges[(b, a)] = draw(w)
    return ns + nd, edges


@settings(max_examples=300, deadline=None)
@given(_graphs(), st.randoms(use_true_random=False))
def test_path_table_equals_the_numpy_floyd_warshall(g, rnd):
    n, edges = g
    t = PathTable(n, edges)
    order = list(range(n))
    rnd.shuffle(order)  # rows read in any order, and single cells first
    cells = [(i, j) for i in order for j in order][:5]
    assert all(isinstance(t[i, j], int) for i, j in cells)
    got = {i: t.row(i) for i in order}
    assert [list(got[i]) for i in range(n)] == ref.dist_table(n, edges).tolist()
    assert all(t[i, j] == got[i][j] and t[i][j] == got[i][j] for i in range(n) for j in range(n))


@pytest.mark.parametrize("office", OFFICES + [(110, 1, 8)], ids=lambda o: "gen-%d-%d-%d" % o)
def test_model_table_equals_the_numpy_floyd_warshall(office):
    m = Model(_office(*office))
    want = ref.model_table(m)
    assert [tuple(r) for r in m.dist.rows()] == [tuple(r) for r in want.tolist()]
    assert m.dist_array.dtype == np.int64 and np.array_equal(m.dist_array, want)


def test_model_table_with_closed_doors_and_failures_equals_the_numpy_one():
    w = _office(20, 3, 8)
    closed = {d.id: 0.0 for d in w.doors[::3]}
    failures = {(d.sectors[0], d.id): 3 for d in w.doors[1::4]}
    failures.update({(d.id, d.sectors[1]): 1 for d in w.doors[2::5]})
    m = Model(w, closed, failures=failures)
    assert [list(r) for r in m.dist.rows()] == ref.model_table(m).tolist()


@pytest.mark.parametrize("office", OFFICES, ids=lambda o: "gen-%d-%d-%d" % o)
def test_dmin_equals_the_numpy_dmin(office):
    m = Model(_office(*office))
    table = ref.model_table(m)
    rnd = random.Random(7)
    goal = list(m.goal)
    for _ in range(30):
        unexplored = frozenset(rnd.sample(goal, rnd.randint(0, len(goal))))
        rows = rnd.sample(range(m.n), rnd.randint(0, m.n))
        assert m.dmin(unexplored) == tuple(ref.dmin(table, unexplored).tolist())
        assert m.dmin(unexplored, rows) == tuple(ref.dmin(table, unexplored, rows).tolist())


# ---- the float routines numpy called -------------------------------------------------

_coord = st.one_of(st.floats(-20, 20, allow_nan=False),
                   st.integers(-200, 200).map(lambda k: k * 0.1),
                   st.integers(-40, 40).map(lambda k: k * 0.05 + 3.0))


def test_hypot_of_abs_complex_is_numpys_and_math_hypot_is_not():
    rng = np.random.default_rng(3)
    k = np.arange(-150, 151) * 0.1
    a, b = (x.ravel() for x in np.meshgrid(k - 0.37, k + 0.123))
    a, b = np.concatenate([a, rng.uniform(-30, 30, 200_000)]), np.concatenate(
        [b, rng.uniform(-30, 30, 200_000)])
    h = np.hypot(a, b).tolist()
    assert [abs(complex(x, y)) for x, y in zip(a.tolist(), b.tolist())] == h
    assert [math.hypot(x, y) for x, y in zip(a.tolist(), b.tolist())] != h  # why not math's


def test_cos_and_sin_of_the_rays_are_numpys():
    rng = np.random.default_rng(4)
    ths = np.concatenate([rng.uniform(-10, 10, 20_000), np.arange(-16, 17) * math.pi / 8])
    for th in ths.tolist():
        ang = th + np.asarray(RAY_ANGLES)
        assert [math.cos(th + a) for a in RAY_ANGLES] == np.cos(ang).tolist()
        assert [math.sin(th + a) for a in RAY_ANGLES] == np.sin(ang).tolist()


@settings(max_examples=500, deadline=None)
@given(st.lists(_coord, min_size=8, max_size=8), st.booleans(), st.booleans())
def test_point_and_segment_distances_equal_numpys(c, disc, touch):
    a, b, p, q = (c[0], c[1]), (c[2], c[3]), (c[4], c[5]), (c[6], c[7])
    if disc:
        q = p  # zero-length: a door disc or a body
    if touch:
        b = p  # a shared end point
    A, B, P, Q = (np.array([x]) for x in (a, b, p, q))
    assert _pt_seg(*p, *a, *b) == ref.pt_seg(P, A, B)[0]
    assert seg_dist(a, b, p, q) == ref.seg_dist(A, B, P, Q)[0]


def test_door_line_and_lattices_are_numpys():
    assert list(_DOOR_LINE) == np.arange(-1.2, 1.2001, 0.05).tolist()
    rnd = random.Random(5)
    for _ in range(200):
        rects = [(rnd.uniform(-5, 5), rnd.uniform(-5, 5)) for _ in range(rnd.randint(1, 3))]
        rects = [(x, y, x + rnd.choice([0.1, 0.6, rnd.uniform(0, 6)]),
                  y + rnd.choice([0.3, rnd.uniform(0, 6)])) for x, y in rects]
        inset = rnd.choice([0.0, 0.275, rnd.uniform(0, 1)])
        got = _lattice(rects, inset)
        want = ref.lattice(rects, inset).tolist()
        assert [list(p) for p in got.points()] == want and len(got) == len(want)
        assert [list(got.point(i)) for i in range(len(got))] == want


# ---- ray casts ---------------------------------------------------------------------------

def _poses(world, k, rnd):
    """Random poses over the world, headings at random, on and near the axes."""
    near = [0.0, math.pi / 2, -math.pi, math.pi / 4, 1e-6, -1e-6, 1.0000001e-6, 2e-6, 1e-9,
            math.pi / 2 + 1e-7, 3 * math.pi / 4 - 5e-7]
    for _ in range(k):
        x = rnd.choice([rnd.uniform(-0.5, world.width + 0.5), round(rnd.uniform(0, world.width), 1)])
        y = rnd.choice([rnd.uniform(-0.5, world.height + 0.5), round(rnd.uniform(0, world.height), 2)])
        th = rnd.choice([rnd.uniform(-math.pi, math.pi), rnd.choice(near)])
        yield x, y, th


@pytest.mark.parametrize("office", OFFICES, ids=lambda o: "gen-%d-%d-%d" % o)
def test_ray_cast_equals_numpys_on_offices(office):
    w = _office(*office)
    walls = map_walls(w)
    np_walls = ref.map_walls(w)
    assert np.array_equal(np.array(walls).reshape(-1, 2, 2), np_walls)
    rnd = random.Random(office[0])
    for reach in (4.275, 1.0):
        rays = _Rays(walls, reach)
        for x, y, th in _poses(w, 3000, rnd):
            assert rays.cast(x, y, th) == tuple(ref.raycast(x, y, th, np_walls, reach).tolist())


def test_ray_cast_of_a_pose_with_inf_or_nan_is_numpys():
    w = _office(6, 1, 3)
    walls, np_walls = map_walls(w), ref.map_walls(w)
    rays = _Rays(walls, 4.275)
    bad = (math.inf, -math.inf, math.nan)
    with np.errstate(invalid="ignore"):
        for pose in [(b, 2.0, 0.3) for b in bad] + [(2.0, b, 0.3) for b in bad] + [
                (2.0, 2.0, b) for b in bad] + [(300.0, 2.0, 0.3), (2.0, 2.0, 1e9)]:
            assert rays.cast(*pose) == tuple(ref.raycast(*pose, np_walls, 4.275).tolist())


def test_ray_cast_far_from_every_wall_is_numpys():
    walls = [((0.0, 0.0), (1.0, 0.0)), ((0.0, 0.0), (0.0, 1.0))]
    rays = _Rays(walls, 2.0)
    np_walls = np.array(walls).reshape(-1, 2, 2)
    for _ in range(2):  # twice: the (empty) cell is kept
        assert rays.cast(10.0, 10.0, 0.1) == (math.inf,) * 8
    assert rays.cast(0.5, 1.5, -math.pi / 2 + 0.01) == tuple(
        ref.raycast(0.5, 1.5, -math.pi / 2 + 0.01, np_walls, 2.0).tolist())


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_coord, _coord, _coord, _coord, st.integers(0, 3)), min_size=1,
                max_size=25),
       st.lists(st.tuples(_coord, _coord, st.floats(-7, 7)), min_size=1, max_size=10),
       st.floats(0.5, 8))
def test_ray_cast_equals_numpys_on_any_walls(ws, poses, reach):
    """Axis-aligned, oblique and zero-length walls, poses on the walls' lines too."""
    walls = []
    for x0, y0, x1, y1, kind in ws:
        b = [(x1, y0), (x0, y1), (x1, y1), (x0, y0)][kind]  # h, v, oblique, zero-length
        walls.append(((x0, y0), b))
    np_walls = np.array(walls, dtype=np.float64).reshape(-1, 2, 2)
    rays = _Rays(walls, reach)
    for x, y, th in poses + [(walls[0][0][0], walls[0][0][1], 0.0)]:
        assert rays.cast(x, y, th) == tuple(ref.raycast(x, y, th, np_walls, reach).tolist())


# ---- the waypoint search -------------------------------------------------------------

def _np_obstacles(obs: _Obstacles) -> ref.Obstacles:
    return ref.Obstacles(np.array(obs.a, dtype=np.float64).reshape(-1, 2),
                         np.array(obs.b, dtype=np.float64).reshape(-1, 2),
                         np.array(obs.clear, dtype=np.float64))


def _np_candidates(c: _Candidates) -> np.ndarray:
    return np.array(list(c.points()), dtype=np.float64).reshape(-1, 2)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 40), st.integers(0, 60), st.booleans())
def test_plan_path_equals_numpys_on_random_obstacles(seed, m, k, lattice):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 8, (m, 2))
    b = a + rng.uniform(-1.5, 1.5, (m, 2)) * (rng.uniform(size=(m, 1)) < 0.7)  # some discs
    axis = rng.uniform(size=m) < 0.5
    b[axis, 1] = a[axis, 1]  # some axis-aligned walls
    obs = _Obstacles(tuple(map(tuple, a.tolist())), tuple(map(tuple, b.tolist())),
                     tuple(rng.uniform(0.2, 0.6, m).tolist()))
    if lattice:
        cand = _lattice([(0, 0, k / 8, 8)], 0.3)
    else:
        cand = _Candidates((), tuple(map(tuple, rng.uniform(0, 8, (k, 2)).tolist())))
    p, g = tuple(rng.uniform(0, 8, 2).tolist()), tuple(rng.uniform(0, 8, 2).tolist())
    got = plan_path(p, g, obs, cand)
    assert got == ref.plan_path(p, g, _np_obstacles(obs), _np_candidates(cand))


def _operators(world, stages=None):
    """(vertex, action, pose, park, bodies) of the operators of a logical run."""
    planner = Planner(world, bodies=True)
    run = simulate(world, "event", planner, max_stages=stages)
    m = planner.model()
    for rec in run.stages:
        plan = planner.plan(rec.input)
        if plan.status in (DONE, UNREACHABLE):
            continue
        spots = park_spots(m, rec.input, plan.actions)
        bodies = tuple(b.position for b in rec.input.bodies)
        for mem, a in zip(rec.input.members, plan.actions):
            v, p = m.index[mem.vertex], mem.position
            if a.is_wait and spots.get(mem.robot) is None:
                continue
            tgt = spots[mem.robot] if a.is_wait else m.centres[m.result(v, a)]
            th = math.atan2(tgt[1] - p[1], tgt[0] - p[0])
            yield v, a, (p[0], p[1], th), spots.get(mem.robot), bodies


@pytest.mark.parametrize("name", ["paper-office", "gen-20-3-8"])
def test_obstacles_candidates_and_paths_of_every_operator_equal_numpys(name):
    world = load_world(name) if not name.startswith("gen") else _office(20, 3, 8)
    m = Model(world)
    c = Controller(m)
    n = waypoints = 0
    for v, a, pose, park, bodies in _operators(world):
        c.set_operator(v, a, pose, 0.0, park=park, bodies=bodies)
        if a.is_wait:  # a parking drive
            sec = m.sectors[v]
            want = ref.lattice([(sec.xmin, sec.ymin, sec.xmax, sec.ymax)], c.radius)
        else:
            want = ref.candidates_for(c, v, a)
        assert [list(q) for q in c._candidates.points()] == want.tolist()
        own = c._door if not a.is_wait else None
        secs = c._sectors_for(v, a) if not a.is_wait else [m.sectors[v]]
        want = ref.near_obstacles(c, secs, own)
        assert (c._obstacles.a, c._obstacles.b, c._obstacles.clear) == (
            tuple(map(tuple, want.a.tolist())), tuple(map(tuple, want.b.tolist())),
            tuple(want.clear.tolist()))
        # from the start and from points around it (a replan off the leg)
        for dx, dy in ((0, 0), (0.31, -0.2), (-0.45, 0.4)):
            p = (pose[0] + dx, pose[1] + dy)
            got = plan_path(p, c._goal, c._obstacles, c._candidates)
            assert got == ref.plan_path(p, c._goal, _np_obstacles(c._obstacles),
                                        _np_candidates(c._candidates))
            waypoints += len(got) > 1
        n += 1
    assert n > 50 and waypoints > 10  # the search found waypoints, not only straight lines


# ---- whole controllers -----------------------------------------------------------------

@pytest.mark.parametrize("name", ["paper-office", "gen-12-2-6"])
def test_controller_commands_equal_the_numpy_controllers(name):
    """A kinematic robot driven by the new controller; the numpy one sees the same
    scans and must answer the same commands, tick for tick."""
    world = load_world(name) if not name.startswith("gen") else _office(12, 2, 6)
    m = Model(world)
    new, old = Controller(m), ref.NumpyController(m)
    ticks = 0
    for k, (v, a, pose, park, bodies) in enumerate(_operators(world, 40)):
        if k % 2:
            pose = (pose[0], pose[1], round(pose[2] / (math.pi / 2)) * (math.pi / 2))  # on an axis
        for c in (new, old):
            c.set_operator(v, a, pose, 0.0, park=park, bodies=bodies)
        vert = v
        for i in range(150):
            ranges = new.expected_ranges(pose)
            assert ranges == old.expected_ranges(pose)
            ranges = tuple(r - 0.3 if j == i % 8 else r for j, r in enumerate(ranges))  # an obstacle
            cmd = new.step(i * 0.05, pose, ranges, vert)
            assert cmd == old.step(i * 0.05, pose, ranges, vert) and new.path == old.path
            ticks += 1
            if cmd.state in ("done", "failed") or (cmd.state == "idle" and new._park is None):
                break
            pose = (pose[0] + cmd.vel * 0.05 * math.cos(pose[2]),
                    pose[1] + cmd.vel * 0.05 * math.sin(pose[2]), pose[2] + cmd.omega * 0.05)
            vert = m.localise(pose[:2], vert)
            if vert is None:
                break
    assert ticks > 1000


# ---- parking -------------------------------------------------------------------------

@pytest.mark.parametrize("office", [(12, 1, 4), (20, 3, 8)], ids=lambda o: "gen-%d-%d-%d" % o)
def test_park_spots_of_a_run_equal_numpys(office):
    world = _office(*office)
    planner = Planner(world, bodies=True)
    run = simulate(world, "event", planner)
    m = planner.model()
    moved = 0
    for rec in run.stages:
        plan = planner.plan(rec.input)
        acts = plan.actions if plan.status not in (DONE, UNREACHABLE) else ()
        if acts:
            got = park_spots(m, rec.input, acts)
            assert got == ref.park_spots(m, rec.input, acts)
            moved += sum(s is not None for s in got.values())
    assert moved > 0


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 8), st.booleans())
def test_parking_spot_choice_equals_numpys(seed, k, on_lattice):
    world = _office(12, 2, 6)
    m = Model(world)
    rnd = random.Random(seed)
    v = rnd.randrange(m.n_sectors)
    sec = m.sectors[v]

    def point():
        x, y = rnd.uniform(sec.xmin, sec.xmax), rnd.uniform(sec.ymin, sec.ymax)
        return Point(round(x, 1), round(y, 1)) if on_lattice else Point(x, y)
    p = point()
    others = [point() for _ in range(k)]
    r = world.params.robot_diameter / 2.0
    assert _clear(m, v, p, r, others) == ref.clear(m, v, p, r, others)
    assert _choose(m, v, p, r, others) == ref.choose(m, v, p, r, others)
