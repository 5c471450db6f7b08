"""The `route` planner: exact drive times, exact small solves, determinism across processes,
never below the optimum, complete on generated worlds (doors closed too), stable routes."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from shared.core.logsim import simulate
from shared.core.model import INF, Model
from shared.core.planners import Planner
from shared.core.planners.base import Context
from shared.core.planners import route as R
from shared.core.planners.optimal import optimal_makespan, robot_table
from shared.core.planners.timegraph import HOPS, TimeGraph, seconds
from shared.core.stage import StageInput
from shared.core.worldfile import load_world
from shared.core.worldgen import generate

ROOT = Path(__file__).resolve().parents[2]


def _ctx(planner: Planner, st: StageInput) -> Context:
    m, g, un = planner.game(st)
    return Context(st, m, g, tuple(m.index[x.vertex] for x in st.members), un, "exact", 0)


@pytest.mark.parametrize("seed", range(6))
def test_first_entry_times_equal_the_optimum_s_single_robot_tables(seed):
    world = generate(3 + seed % 4, seed, robots=3, same_sector=seed % 2 == 0, back_door=0.3)
    m = Planner(world).model()
    tg = TimeGraph(m, expected=False)
    for r in world.robots:
        v = m.index[r.sector]
        reach = tg.reach((v, round(r.position.x * 1e6), round(r.position.y * 1e6)))
        goals = [g for g in range(m.n_sectors) if g != v]
        table, _ = robot_table(m, v, r.position, goals)
        for i, g in enumerate(goals):
            # positions are carried in micrometres: a few um of rounding per drive
            assert seconds(reach.first[g]) == pytest.approx(table[1 << i], abs=1e-5)


@pytest.mark.parametrize("seed", range(4))
def test_a_door_believed_less_open_costs_the_same_extra_from_every_approach(seed):
    """The expected extra attempts are a penalty of the door, not of where FindDoor leaves
    the robot: scaling the approach-dependent drive made a detour through a neighbouring
    door worth taking to approach straighter, and a physical robot oscillated there."""
    world = generate(10, seed, robots=8, back_door=0.3)
    prior = TimeGraph(Planner(world).model(), expected=True)
    for d in world.doors:
        low = TimeGraph(Model(world, {d.id: d.open_probability / 64}), expected=True)
        want = 63 * 2 * d.radius
        extras = []
        for s in prior.states:
            if prior.model.ids[s[0]] not in d.sectors:
                continue
            before = {(a, x): w for w, a, x in prior.moves(s)}
            for w, a, x in low.moves(s):
                if a.op == "FD" and prior.model.ids[a.target] == d.id:
                    extras.append((w - before[(a, x)]) / HOPS / 1e9)
        assert extras
        assert max(extras) - min(extras) < 1e-8 and extras[0] == pytest.approx(want, abs=1e-8)


def _chain(p, i, route):
    s, w = p.starts[i], 0
    for g in route:
        w += p.W[s][g]
        s = p.E[s][g]
    return w


def _brute(p) -> tuple[int, int]:
    """min (max, sum) over every assignment and order (tiny problems only)."""
    n, G = len(p.starts), len(p.goals)
    best = None
    for owner in itertools.product(range(n), repeat=G):
        per = [[g for g in range(G) if owner[g] == i] for i in range(n)]
        ws = [min(_chain(p, i, list(o)) for o in itertools.permutations(r)) for i, r in enumerate(per)]
        key = (max(ws), sum(ws))
        best = key if best is None or key < best else best
    return best


def _stage_problems(world, n, planner="greedy", lo=2, hi=5):
    run = simulate(world, "event", planner=planner, robots=tuple(range(1, n + 1)))
    pl = Planner(world)
    for rec in run.stages:
        ctx = _ctx(pl, rec.input)
        if lo <= len(ctx.unexplored) <= hi:
            yield ctx


@pytest.mark.parametrize("together", [False, True], ids=["spread", "together"])
def test_exact_solve_is_the_brute_force_minimum(together):
    checked = 0
    for seed in (1, 2):
        world = generate(5, seed, robots=3, same_sector=together, back_door=0.3)
        for ctx in list(_stage_problems(world, 3))[::2]:
            p, _ = R.build(ctx)
            routes = R.exact(p)
            ws = R.route_weights(p, routes)
            assert (max(ws), sum(ws)) == _brute(p)
            assert sorted(g for r in routes for g in r) == list(range(len(p.goals)))
            checked += 1
    assert checked >= 4


def test_local_search_reaches_the_exact_minimum_on_small_problems():
    for seed in (1, 2, 3):
        world = generate(16, seed, robots=8, same_sector=True, back_door=0.2)
        for ctx in list(_stage_problems(world, 8, lo=5, hi=8))[::3]:
            p, _ = R.build(ctx)
            ws_exact = R.route_weights(p, R.exact(p))
            ws_ls = R.route_weights(p, R._Search(p, R.BUDGET).run())
            assert max(ws_ls) == max(ws_exact)


@pytest.mark.parametrize("together", [False, True], ids=["spread", "together"])
def test_route_never_beats_the_optimum_and_matches_it_on_small_offices(together):
    ratios = []
    for seed in range(1, 9):
        world = generate(5, seed, robots=4, same_sector=together, back_door=0.2)
        m = Planner(world).model()
        verts = [m.index[r.sector] for r in world.robots]
        best = optimal_makespan(m, verts, [r.position for r in world.robots],
                                frozenset(m.goal) - set(verts))
        run = simulate(world, "event", planner="route")
        assert run.status == "complete"
        # 1 um per stage of slack: stage inputs carry positions in micrometres
        assert run.makespan >= best - 1e-6 * (len(run.stages) + 1)
        ratios.append(run.makespan / best)
    assert sorted(ratios)[len(ratios) // 2] <= 1.0 + 1e-4


@pytest.mark.parametrize("rooms,seed,teams", [(5, 9, (4, 5, 6, 7, 8)), (5, 15, (2,)),
                                              (16, 9, (6, 7, 8)), (16, 14, (6,))])
def test_route_never_beats_the_optimum_or_a_bound_on_the_teams_that_did(rooms, seed, teams):
    """These teams (robots starting together) beat the offline optimum (small offices) or the
    lower bound (medium) by up to 0.9 %: a robot that re-decided in the middle of an
    operator took a bent path the operator model of the optimum and the bounds has no
    states for. An operator in progress is now finished first (Member.doing)."""
    from shared.core.planners.bounds import lower_bound

    world = generate(rooms, seed, robots=8, same_sector=True, back_door=0.2)
    m = Planner(world).model()
    for n in teams:
        starts = [r for r in world.robots if r.id <= n]
        verts = [m.index[r.sector] for r in starts]
        un = frozenset(m.goal) - set(verts)
        pos = [r.position for r in starts]
        best = optimal_makespan(m, verts, pos, un) if rooms == 5 else \
            lower_bound(m, verts, pos, un, milp_goals=0, milp_robots=99).value
        run = simulate(world, "event", planner="route", robots=tuple(range(1, n + 1)))
        assert run.status == "complete"
        assert run.makespan >= best - 1e-6 * (len(run.stages) + 1), (n, run.makespan, best)


def test_a_member_in_the_middle_of_an_operator_finishes_it_first():
    import dataclasses

    world = generate(16, 9, robots=8, same_sector=True, back_door=0.2)
    run = simulate(world, "event", planner="route", robots=tuple(range(1, 7)))
    pl = Planner(world)
    busy = [(rec, i) for rec in run.stages for i, x in enumerate(rec.input.members) if x.doing]
    assert len(busy) > 20
    kept = 0
    for rec, i in busy:
        x = rec.input.members[i]
        ctx = _ctx(pl, rec.input)
        a = R.doing(ctx, i)
        if a is not None:  # still admissible and not finished: it is the member's action
            assert f"{a.op} {ctx.model.ids[a.target]}" == x.doing
            assert pl.plan(rec.input).actions[i] == a
            kept += 1
    assert kept > 20

    def with_doing(st, i, d):
        return dataclasses.replace(st, members=tuple(
            dataclasses.replace(x, doing=d) if k == i else x for k, x in enumerate(st.members)))

    # an operator that is not admissible from the member's vertex is ignored: the plan is
    # the one of the same stage without it
    rec, i = busy[0]
    bad = with_doing(rec.input, i, "GT nowhere")
    assert R.doing(_ctx(pl, bad), i) is None
    assert pl.plan(bad).actions == pl.plan(with_doing(rec.input, i, "")).actions


def _reachable(world, beliefs) -> bool:
    m = Planner(world).model(tuple((d, round(p * 1e6)) for d, p in beliefs.items()))
    starts = [m.index[r.sector] for r in world.robots]
    return all(any(m.dist[v, g] != INF for v in starts) for g in m.goal)


def _closable(world) -> list[str]:
    """Doors closed one after another (file order) while every goal stays reachable."""
    closed: dict[str, float] = {}
    for d in world.doors:
        trial = dict(closed, **{d.id: 0.0})
        if _reachable(world, trial):
            closed = trial
    return sorted(closed)


@pytest.mark.parametrize("rooms,seeds", [(5, 8), (9, 6), (16, 3)])
def test_route_completes_generated_worlds_with_doors_closed(rooms, seeds):
    """Doors the team knows are closed (belief 0): complete whenever every goal sector is
    still reachable, 'unreachable' otherwise; and with doors believed less open than the
    map says (after failed traversals) too."""
    outcomes = []
    for seed in range(seeds):
        world = generate(rooms, seed, robots=1 + seed % 4, same_sector=seed % 2 == 1,
                         back_door=0.3)
        doors = [d.id for d in world.doors]
        for closed in (_closable(world), doors[seed % len(doors)::4]):
            beliefs = {d: 0.0 for d in closed}
            run = simulate(world, "event", planner="route", beliefs=beliefs)
            want = "complete" if _reachable(world, beliefs) else "unreachable"
            assert run.status == want, (rooms, seed, closed, run.status)
            outcomes.append((want, len(closed)))
            if want == "complete":
                assert set(run.visited) >= set(world.goal)
        lowered = {d.id: d.open_probability / 16 for d in world.doors[::2]}
        assert simulate(world, "event", planner="route", beliefs=lowered).status == "complete"
    assert any(w == "complete" and k > 0 for w, k in outcomes)
    assert any(w == "unreachable" for w, k in outcomes)


@pytest.mark.parametrize("together", [False, True], ids=["spread", "together"])
def test_route_completes_generated_offices_in_both_modes(together):
    for seed in range(4):
        world = generate(12 + 4 * seed, seed, robots=2 + 2 * seed, same_sector=together,
                         back_door=0.2)
        for mode in ("event", "sync"):
            run = simulate(world, mode, planner="route")
            assert run.status == "complete", (seed, mode)


@pytest.mark.parametrize("seed,together", [(5, True), (15, True), (23, False), (29, True)])
def test_one_robot_completes_medium_offices_that_used_to_livelock(seed, together):
    """With one robot, list scheduling and the nearest-neighbour split are the same tour;
    without a third start the searches of consecutive stages alternated between two routes
    and the robot between two places until the stage cap (these four worlds)."""
    world = generate(16, seed, robots=8, same_sector=together, back_door=0.2)
    run = simulate(world, "event", planner="route", robots=(1,))
    assert run.status == "complete", (seed, together, len(run.stages))
    assert set(run.visited) >= set(world.goal)


def route_changes(world, robots, planner="route") -> tuple[int, int]:
    """(route changes, quiet stages) of a logical run: a quiet stage brings no new visit,
    door belief or membership; a change is any robot's route (its goal sectors in order)
    differing from the stage before."""
    run = simulate(world, "event", planner=planner, robots=robots)
    pl = Planner(world)
    prev = None
    changes = quiet = 0
    for rec in run.stages:
        st = rec.input
        ctx = _ctx(pl, st)
        p, routes, _ = R.routes_of(ctx)
        cur = (st.visited, st.beliefs, tuple(x.robot for x in st.members),
               [[p.goals[g] for g in r] for r in routes])
        if prev is not None and prev[:3] == cur[:3]:
            quiet += 1
            changes += prev[3] != cur[3]
        prev = cur
    return changes, quiet


@pytest.mark.parametrize("together", [False, True], ids=["spread", "together"])
def test_routes_never_change_on_quiet_stages_while_solved_exactly(together):
    """Small offices (at most EXACT_GOALS goals from the first stage on): every stage is the
    exact optimum, which a quiet stage cannot change."""
    total = 0
    for seed in range(1, 7):
        world = generate(5, seed, robots=6, same_sector=together, back_door=0.2)
        for n in (2, 4, 6):
            changes, quiet = route_changes(world, tuple(range(1, n + 1)))
            assert changes == 0, (seed, n)
            total += quiet
    assert total > 20


def test_routes_never_change_on_quiet_stages_of_medium_offices():
    """Beyond EXACT_GOALS the local search from where the robots stand found other routes
    at 1332 of 12236 quiet stages (benchmarks/results/quality.md); the routes a quiet stage
    carries (Member.route) are kept."""
    total = 0
    for seed, together in ((1, False), (2, True), (3, True)):
        world = generate(16, seed, robots=8, same_sector=together, back_door=0.2)
        for n in (4, 8):
            changes, quiet = route_changes(world, tuple(range(1, n + 1)))
            assert changes == 0, (seed, together, n)
            total += quiet
    assert total > 100


def test_carried_routes_are_kept_only_while_they_cover_the_goal_exactly():
    import dataclasses

    world = generate(16, 2, robots=8, same_sector=True, back_door=0.2)
    run = simulate(world, "event", planner="route", robots=(1, 2, 3, 4))
    pl = Planner(world)
    rec = next(r for r in run.stages if any(m.route for m in r.input.members))
    st = rec.input
    ctx = _ctx(pl, st)
    p, routes, _ = R.routes_of(ctx)
    assert R.committed(p, ctx) == routes  # kept as carried
    bare = dataclasses.replace(st, members=tuple(dataclasses.replace(m, route=())
                                                 for m in st.members))
    fresh = R.solve(*R.build(_ctx(pl, bare))[:1])
    carried = [list(m.route) for m in st.members]
    longest = max(range(len(carried)), key=lambda i: len(carried[i]))
    assert len(carried[longest]) >= 2
    broken = {
        "a goal left out": [r[:-1] if i == longest else r for i, r in enumerate(carried)],
        "a goal twice": [r + carried[longest][:1] if i != longest else r
                         for i, r in enumerate(carried)],
        "a visited sector": [r + [st.visited[0]] if i == longest else r
                             for i, r in enumerate(carried)],
    }
    for why, bad in broken.items():
        alt = dataclasses.replace(st, members=tuple(dataclasses.replace(m, route=tuple(r))
                                                    for m, r in zip(st.members, bad)))
        c = _ctx(pl, alt)
        q, got, _ = R.routes_of(c)
        assert R.committed(q, c) is None, why
        assert got == fresh, why  # solved afresh, as without any carried route


# ---- determinism across processes --------------------------------------------------

_CHILD = r"""
import json, sys
from shared.core.logsim import simulate
from shared.core.planners import Planner
from shared.core.worldgen import generate
from shared.core.worldfile import load_world
out = []
for rooms, seed, n, together in json.loads(sys.argv[1]):
    world = load_world("paper-office") if rooms == 0 else generate(
        rooms, seed, robots=n, same_sector=together, back_door=0.2)
    pl = Planner(world)
    run = simulate(world, "event", planner="route")
    out.append([[rec.input.digest(), pl.plan(rec.input).solution_digest] for rec in run.stages])
print(json.dumps(out))
"""

CASES = [[0, 0, 3, False], [5, 3, 4, True], [16, 2, 8, True], [16, 5, 4, False]]


def _child(hashseed: str) -> list:
    env = dict(os.environ, PYTHONHASHSEED=hashseed, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(CASES)], env=env,
                         capture_output=True, text=True, timeout=600, check=True)
    return json.loads(out.stdout)


@pytest.mark.timeout(600)
def test_replicas_in_two_processes_agree_on_every_digest_of_whole_runs():
    a, b = _child("0"), _child("4242")
    assert len(a) == len(CASES)
    assert a == b
    assert all(len(run) > 3 for run in a)


# Solution digests of the first stages of bundled and generated worlds under `route`
# (input digest[:16], solution digest[:16]). A change here changes every replica's
# answer: regenerate only for an intended change of the planner. (Regenerated when quiet
# stages began to carry the routes of the stage before, and again when members in the
# middle of an operator began to carry it (Member.doing): the same joint actions on these
# stages both times, compared side by side; new input digests.)
GOLDEN = {
    "paper-office": [
        ["96f461a10cc10caa", "38856104318fb487"],
        ["20391c41471c3cb2", "7b9fb856754eb3ff"],
        ["494e5775015b5e3c", "445a8736f1b9c85f"],
        ["c32f4d0b4ce96bfa", "46bdc4f0b50b25e3"],
        ["9b3e3ef22972e270", "d69abdca611535a4"],
    ],
    "gen-16-2-8-together": [
        ["e96347c875d19602", "16c0871c058187a8"],
        ["09c8664a3c66f5ba", "979682ffc8a827d9"],
        ["a77197d5ab62e1f3", "8622e58025536583"],
        ["b7909d8e920cb793", "02d87ab52a9b469e"],
        ["8b9738bedaf5803e", "7b5883345c0b3fac"],
    ],
    "gen-16-5-4-spread": [
        ["496e47501ef23a60", "d0dbf84a85e023e8"],
        ["e379c5c11e27b43e", "4c9236ab60b992ee"],
        ["ef1d7823a6e86e3f", "2f54e1b5867d6e8c"],
        ["fe3223249e576e6d", "2cf80912869a7977"],
        ["d1841915f792ad60", "992350c05c6878b7"],
    ],
}


def _golden_worlds():
    return {"paper-office": load_world("paper-office"),
            "gen-16-2-8-together": generate(16, 2, robots=8, same_sector=True, back_door=0.2),
            "gen-16-5-4-spread": generate(16, 5, robots=4, back_door=0.2)}


def golden_digests() -> dict[str, list[list[str]]]:
    out = {}
    for name, world in _golden_worlds().items():
        run = simulate(world, "event", planner="route", max_stages=5)
        pl = Planner(world)
        out[name] = [[rec.input.digest()[:16], pl.plan(rec.input).solution_digest[:16]]
                     for rec in run.stages[:5]]
    return out


def test_golden_digests_of_the_first_stages():
    assert golden_digests() == GOLDEN


@pytest.mark.parametrize("together", [False, True], ids=["spread", "together"])
def test_lower_bounds_never_exceed_the_optimum(together):
    from shared.core.planners.bounds import lower_bound

    for seed in range(1, 7):
        world = generate(5, seed, robots=8, same_sector=together, back_door=0.2)
        m = Planner(world).model()
        for n in (1, 2, 4, 8):
            starts = [r for r in world.robots if r.id <= n]
            verts = [m.index[r.sector] for r in starts]
            un = frozenset(m.goal) - set(verts)
            best = optimal_makespan(m, verts, [r.position for r in starts], un)
            b = lower_bound(m, verts, [r.position for r in starts], un, time_limit=20)
            assert 0 < b.value <= best + 1e-9, (seed, n, b, best)
            assert max(b.far, b.per_robot, b.pigeon, b.relaxed or 0) - 1e-5 <= best + 1e-9


def test_quality_benchmark_counts_route_changes_as_this_test_does():
    """benchmarks/quality.py counts route changes at quiet stages from the routes the
    planner computed while it played; the count must be the one recomputed here."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import quality as Q
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    world = generate(12, 4, robots=4, same_sector=True, back_door=0.2)
    R.routes_of, saved = Q._traced_routes_of, R.routes_of
    try:
        p = Q._Timed(world)
        run = simulate(world, "event", p, robots=(1, 2, 3, 4), name="route")
    finally:
        R.routes_of = saved
    # every stage planned, and the final (done) plan, which has no routes
    assert len(p.trace) == len(run.stages) + 1
    assert all(r is not None for _, r in p.trace[:-1]) and p.trace[-1][1] is None
    got = Q.route_changes(p.trace)
    assert got == route_changes(world, (1, 2, 3, 4))
    assert got[1] > 5
    assert Q.route_changes([(1, [[3]]), (1, [[4]]), (2, [[4]]), (2, [[4]])]) == (1, 2)
