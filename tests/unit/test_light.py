"""Light agents (issue 18): the own routines that replace scipy in an agent return what
scipy returns, and an agent's process does not import the heavy libraries: no scipy, and
with the default planner and the worldsim body no numpy either (the routines that replace
numpy are checked against it in tests/unit/test_numpy_free.py)."""


import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from shared.core.model import INF, Model, PathTable
from shared.core.solvers import min_assignment
from shared.core.worldgen import generate
from tests.imports import modules_after


@st.composite
def _graphs(draw):
    n = draw(st.integers(1, 14))
    pairs = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))
    edges = draw(st.dictionaries(pairs, st.integers(1, 10**12), max_size=3 * n))
    return n, {e: w for e, w in edges.items() if e[0] != e[1]}


def _scipy_table(n, edges):
    if not edges:
        d = np.full((n, n), np.inf)
        np.fill_diagonal(d, 0)
    else:
        rows, cols = zip(*edges)
        g = csr_matrix((np.asarray(list(edges.values()), dtype=np.float64), (rows, cols)),
                       shape=(n, n))
        d = dijkstra(g, directed=True)
    return np.where(np.isinf(d), INF, d).astype(np.int64)


@settings(max_examples=200, deadline=None)
@given(_graphs())
def test_all_pairs_table_equals_scipy_dijkstra(g):
    n, edges = g
    got = PathTable(n, edges).rows()
    assert all(type(x) is int for r in got for x in r)
    assert np.array_equal(np.array(got, dtype=np.int64).reshape(n, n), _scipy_table(n, edges))


def test_all_pairs_table_of_generated_offices_equals_scipy():
    for rooms, seed in ((6, 1), (20, 2), (40, 1)):
        m = Model(generate(rooms=rooms, seed=seed, robots=3))
        edges = {e: x.weight for e, x in m.edges.items()}
        assert np.array_equal(m.dist_array, _scipy_table(m.n, edges))


@st.composite
def _matrices(draw):
    rows = draw(st.integers(1, 7))
    cols = draw(st.integers(rows, rows + 6))
    cell = st.one_of(st.none(), st.integers(-10**14, 10**14))
    m = [[draw(cell) for _ in range(cols)] for _ in range(rows)]
    for r in range(rows):  # a private column per row, as the exact solver builds them
        m[r][cols - rows + r] = draw(st.integers(-10**14, 10**14))
    return m


@settings(max_examples=300, deadline=None)
@given(_matrices())
def test_min_assignment_total_equals_scipy(m):
    got = min_assignment(m)
    assert len(set(got)) == len(got)  # distinct columns
    assert all(m[r][c] is not None for r, c in enumerate(got))
    a = np.array([[np.inf if x is None else float(x) for x in row] for row in m])
    rr, cc = linear_sum_assignment(a)
    assert sum(m[r][c] for r, c in enumerate(got)) == sum(m[r][c] for r, c in zip(rr, cc))


def _imported(code: str) -> set[str]:
    return {m.split(".")[0] for m in modules_after(code)}


_HEAVY = {"numpy", "scipy", "networkx", "matplotlib", "pandas"}


def test_agent_imports_no_numpy_nor_scipy():
    mods = _imported("import shared.cli, shared.commands.agent, agent.node")
    assert "zenoh" in mods and "agent" in mods  # the check sees what was imported
    assert not mods & _HEAVY


# An agent (the default worldsim body, planner `game`) through the first stages of a
# generated office: every stage handed to it as the coordinator sends it, scans answered
# by its controller, a kinematic robot driven by the commands (a fake session: no Zenoh)
_AGENT_RUN = """
import math
from agent.node import Agent, AgentConfig
from shared.core.logsim import simulate
from shared.core.planners import Planner
from shared.core.worldgen import generate
from shared.wire.messages import Scan, Stage, encode
from shared.wire.transport import ZenohArgs

class _Pub:
    key_expr = "k"
    def put(self, *a, **kw):
        pass

class _Session:
    def declare_publisher(self, *a, **kw):
        return _Pub()

w = generate(rooms=20, seed=3, robots=8)
stages = [r.input for r in simulate(w, "event", Planner(w, bodies=True), max_stages=40).stages]
parked = waypoints = ticks = 0
for robot in (1, 2, 5):
    agent = Agent(AgentConfig(robot, ZenohArgs(team=stages[0].team), verbose=False), w, _Session())
    cmds = []
    agent.body.command = lambda tick, vel, omega, e, s: cmds.append((vel, omega))
    tick = 0
    for si in stages:
        tick += 1
        msg = Stage(sender="coordinator", epoch=si.epoch, stage=si.stage, reason="done",
                    input=si.encode(), tick=tick)
        assert agent.handle_stage(encode(msg))
        me = next(m for m in si.members if m.robot == robot)
        x, y, th = me.position[0], me.position[1], 0.0
        for _ in range(12):
            tick += 1
            v = agent.model.localise((x, y), agent.vertex)
            ranges = agent.controller.expected_ranges((x, y, th))
            agent.handle_scan(Scan("worldsim", robot, tick * 0.05, tick, ranges, x, y, th,
                                   agent.model.ids[v] if v is not None else ""))
            vel, omega = cmds[-1]
            x, y, th = x + vel * 0.05 * math.cos(th), y + vel * 0.05 * math.sin(th), th + omega * 0.05
            ticks += 1
            waypoints += len(agent.controller.path) > 2
        parked += agent.held.park is not None
assert parked and waypoints and ticks == 3 * 12 * len(stages), (parked, waypoints, ticks)
"""


def test_an_agent_planning_parking_and_driving_imports_no_numpy():
    mods = _imported(_AGENT_RUN)
    assert "agent" in mods and "zenoh" in mods
    assert not mods & _HEAVY


def test_planning_a_stage_with_the_default_planner_imports_no_numpy():
    mods = _imported(
        "from shared.core.logsim import simulate\n"
        "from shared.core.planners import Planner\n"
        "from shared.core.worldgen import generate\n"
        "w = generate(rooms=20, seed=3, robots=8)\n"
        "r = simulate(w, 'event', Planner(w, bodies=True))\n"
        "assert r.status == 'complete', r.status\n")
    assert not mods & _HEAVY


def test_the_other_planners_import_numpy_only_when_a_stage_names_them():
    mods = _imported(
        "from shared.core.logsim import simulate\n"
        "from shared.core.worldfile import load_world\n"
        "import sys\n"
        "w = load_world('paper-office')\n"
        "simulate(w, 'event', 'game', max_stages=3)\n"
        "assert 'numpy' not in sys.modules\n"
        "simulate(w, 'event', 'greedy', max_stages=3)\n")
    assert "numpy" in mods and "scipy" not in mods


def test_plan_path_of_a_room_sized_lattice_needs_little_memory():
    import random
    import tracemalloc

    from agent.controller import _lattice, _Obstacles, plan_path

    rnd = random.Random(1)
    a = [(rnd.uniform(0, 8), rnd.uniform(0, 6)) for _ in range(80)]
    b = [(x + rnd.uniform(-1, 1), y + rnd.uniform(-1, 1)) for x, y in a]
    obs = _Obstacles(tuple(a), tuple(b), (0.35,) * 80)
    cand = _lattice([(0, 0, 8, 6)], 0.3)
    tracemalloc.start()
    try:
        got = plan_path((0.5, 0.5), (7.5, 5.5), obs, cand)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    from tests import numpy_reference as ref

    assert got == ref.plan_path((0.5, 0.5), (7.5, 5.5), ref.Obstacles(
        np.array(a), np.array(b), np.full(80, 0.35)), np.array(list(cand.points())))
    assert len(cand) > 4000 and peak < 2**20  # (the numpy search in one block: 20 MiB)
