"""Every team finishes: robots that die, freeze and block doorways in real processes.

The run must end (never by a wall timeout) with the outcome the world allows: complete
when the rest of the goal is reachable for the survivors, else `unreachable` naming the
sectors that truly are (behind a door worldsim drew closed, or a body standing in a
door). See docs/protocol.md, "Contention and failures".
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import networkx as nx
import pytest

from shared.core.logsim import simulate
from tests.faults.harness import Team
from tests.unit.test_exits import corridor
from worldsim.physics import draw_doors

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def _office(tmp: Path, rooms: int = 12, seed: int = 1, robots: int = 6,
            layout: str = "office") -> str:
    out = tmp / f"{layout}-{rooms}r-s{seed}.json"
    subprocess.run([sys.executable, "-m", "shared.cli", "worldgen", "--layout", layout,
                    "--rooms", str(rooms), "--seed", str(seed), "--robots", str(robots),
                    "-o", str(out)], check=True, capture_output=True, cwd=ROOT)
    return str(out)


def _exit_clear(world, door, sid: str, bodies) -> bool:
    """Some point across the door's width, 0.22 m beyond its disc on sid's side, is a
    robot diameter from every body (a robot can stand there)."""
    sec = world.sector(sid)
    rd = world.params.robot_diameter
    horizontal = abs(sec.ymin - door.cy) < 1e-6 or abs(sec.ymax - door.cy) < 1e-6
    reach = door.radius + 0.22
    w = max(door.radius - rd / 2, 0.0)
    for k in range(9):
        o = w * (k / 4 - 1)
        if horizontal:
            x, y = door.cx + o, door.cy + (reach if sec.centre.y > door.cy else -reach)
        else:
            x, y = door.cx + (reach if sec.centre.x > door.cx else -reach), door.cy + o
        if all(math.hypot(x - bx, y - by) >= rd for bx, by in bodies):
            return True
    return False


def _truly_unreachable(team: Team, survivors: list[int]) -> set[str]:
    """Goal sectors no survivor can reach through doors worldsim drew open, where no body
    stands in the disc or leaves no room at the exit."""
    world = team.world
    ws = team.world_state()
    truth = draw_doors(world, team.seed)
    bodies = [(r["x"], r["y"]) for r in ws["robots"] if r["id"] not in survivors]
    rad = world.params.robot_diameter / 2
    g = nx.DiGraph()
    g.add_nodes_from([s.id for s in world.sectors] + [d.id for d in world.doors])
    for a, b in world.links:
        g.add_edge(a, b)
        g.add_edge(b, a)
    for d in world.doors:
        if not truth[d.id]:
            continue
        inside = any(math.hypot(x - d.cx, y - d.cy) < d.radius + rad for x, y in bodies)
        for sid in d.sectors:
            if _exit_clear(world, d, sid, bodies):
                g.add_edge(d.id, sid)
                if not inside:
                    g.add_edge(sid, d.id)
    here = [r["vertex"] for r in ws["robots"] if r["id"] in survivors]
    reach = set(here).union(*(nx.descendants(g, v) for v in here))
    return set(world.goal) - reach


def _check_outcome(team: Team, end, survivors: list[int]) -> None:
    assert end.status in ("complete", "unreachable"), end
    if end.status == "unreachable":
        truly = _truly_unreachable(team, survivors)
        assert truly, f"ended unreachable {end.unreachable} but the whole goal was reachable"
        assert set(end.unreachable) <= truly, f"{end.unreachable} named, truly {sorted(truly)}"


def _kill_at(team: Team, victims: list[int], tick: int) -> float:
    team.wait_stage(lambda s: s.tick >= tick, timeout=120)
    t = time.monotonic()
    for v in victims:
        team.kill("agent", v)
    return t


@pytest.mark.parametrize("case", ["one-seeded-1", "one-seeded-2", "two-at-once", "all-but-one"])
def test_agents_killed_in_a_12_room_office_and_the_survivors_finish(tmp_path, case):
    world = _office(tmp_path)
    rng = random.Random(case)
    with Team(tmp_path, world=world) as team:
        team.start()
        ids = list(team.robot_ids)
        n = {"two-at-once": 2, "all-but-one": len(ids) - 1}.get(case, 1)
        victims = sorted(rng.sample(ids, n))
        t_kill = _kill_at(team, victims, rng.randrange(20, 200))
        end = team.wait_end(240)
        survivors = [r for r in ids if r not in victims]
        print(f"\n{case}: killed {victims} at {t_kill:.1f}; END {end.status} "
              f"{end.unreachable} after {end.stages} stages")
        _check_outcome(team, end, survivors)


def test_an_agent_killed_inside_a_doorway_leaves_a_body_the_team_routes_around(tmp_path):
    world = _office(tmp_path)
    with Team(tmp_path, world=world, agent_args=()) as team:
        team.start()
        line = team.wait_for(lambda: next((ln for ln in list(team.lines)
                                           if ln.name.startswith("agent-")
                                           and ln.text.startswith("EVENT")
                                           and "done vertex=d" in ln.text), None),
                             120, "a robot inside a door")
        victim = int(line.name.split("-")[1])
        team.kill("agent", victim)
        end = team.wait_end(240)
        body = team.world_robot(victim)
        print(f"\nagent {victim} killed in {body['vertex']}: END {end.status} {end.unreachable}")
        assert body["vertex"].startswith("d")
        _check_outcome(team, end, [r for r in team.robot_ids if r != victim])


def test_the_paper_office_with_a_braked_body_in_front_of_a_door_ends(tmp_path):
    """Agents 2 and 3 killed at about tick 80: robot 3's body stops in S2 0.6 m in front
    of door D1,2 1 (its first FindDoor). Before, robot 1's FindDoor there timed out for
    ever; now the body leaves no room at that side of the door and robot 1 takes D1,2 2."""
    with Team(tmp_path) as team:
        team.start()
        body = team.wait_for(lambda: (lambda r: r if r["y"] <= 7.15 else None)(
            team.world_robot(3)), 60, "robot 3 at 0.65 m from D1,2 1")
        for v in (2, 3):
            team.kill("agent", v)
        end = team.wait_end(180)
        print(f"\nagents 2, 3 killed with robot 3 at ({body['x']:.2f}, {body['y']:.2f}): "
              f"END {end.status} {end.unreachable} after {end.stages} stages")
        assert end.status == "complete"


def test_an_agent_frozen_across_the_end_exits_within_its_lease_plus_5_s(tmp_path):
    lease = 1.0
    with Team(tmp_path, lease_ms=int(lease * 1000), agent_args=()) as team:
        team.start()
        # robot 1 waits from stage 5 on (Table 1): freeze it there, let the others finish
        team.wait_line("agent", 1, lambda t: t.startswith("ACT") and "action=W()" in t, 120)
        team.signal("agent", 1, signal.SIGSTOP)
        end = team.wait_end(120)
        assert end.status == "complete"
        time.sleep(lease + 1.0)  # well past the end and the lease
        t_cont = team.signal("agent", 1, signal.SIGCONT)
        child = team.child("agent", 1)
        code = child.proc.wait(timeout=lease + 5.0 + 5.0)
        took = time.monotonic() - t_cont
        print(f"\nfrozen agent woke {took:.2f} s before exiting with {code}")
        assert code == 0 and took <= lease + 5.0
        acted = [x for x in team.lines if x.name == "agent-1" and x.t > t_cont
                 and x.text.startswith(("ACT", "EVENT"))]
        assert acted == [], "the agent acted on a stage after the end"


@pytest.mark.parametrize("seed,robots", [(2, 8), (5, 4)])
def test_the_route_planner_ends_behind_doors_drawn_closed(tmp_path, seed, robots):
    """Offices where worldsim (seed 0) draws doors closed, run with `route`: in both a
    robot went to and fro between a corridor and a door for ever (benchmarks/quality.py
    --physical timed out), because a TraverseDoor's time through a door believed nearly
    closed scaled the approach-dependent drive (shared.core.planners.timegraph)."""
    world = _office(tmp_path, rooms=10, seed=seed, robots=8)
    with Team(tmp_path, world=world, robots=robots,
              coordinator_args=("--planner", "route")) as team:
        team.start()
        end = team.wait_end(150)
        print(f"\nroute, office-10r-s{seed}, {robots} robots: END {end.status} "
              f"{end.unreachable} after {end.stages} stages")
        _check_outcome(team, end, list(team.robot_ids))


@pytest.mark.parametrize("layout,rooms,seed,kill", [
    ("chain", 7, 3, True), ("comb", 5, 3, False), ("hall", 6, 3, False), ("grid", 9, 3, True)])
def test_other_layouts_end_with_the_outcome_their_doors_allow(tmp_path, layout, rooms, seed, kill):
    """Shapes worldgen's office never has (rooms door to door, one path of rooms with
    zigzag doors, two corridors, an open hall of linked parts): the team ends by itself
    with what the doors worldsim drew open allow, also with a robot killed on the way."""
    world = _office(tmp_path, rooms=rooms, seed=seed, robots=3, layout=layout)
    with Team(tmp_path, world=world) as team:
        w = team.world
        truth = draw_doors(w, team.seed)
        logical = simulate(dataclasses.replace(w, doors=tuple(d for d in w.doors if truth[d.id])),
                           "event", robots=tuple(r.id for r in w.robots))
        team.start()
        ids = list(team.robot_ids)
        victims = [ids[seed % len(ids)]] if kill else []
        if kill:
            _kill_at(team, victims, 120)
        end = team.wait_end(150)
        print(f"\n{layout}-{rooms}r-s{seed}, killed {victims}: END {end.status} "
              f"{end.unreachable} after {end.stages} stages; logically {logical.status} "
              f"{logical.unreachable} after {len(logical.stages)} stages")
        assert len(logical.stages) > 3  # a world to explore, not one visited at the start
        if not kill:  # what the doors worldsim drew open allow, as the logical team finds
            assert (end.status, set(end.unreachable)) == (logical.status, set(logical.unreachable))
        else:  # a body can only take more away than the closed doors do
            assert set(logical.unreachable) <= set(end.unreachable)
            _check_outcome(team, end, [r for r in ids if r not in victims])


def test_a_corridor_1_m_wide_with_doors_facing_each_other_is_explored(tmp_path):
    """Across a 1 m corridor the straight exit of a door lies in the disc of the door
    facing it: robots shuttled between the two doors, stage after stage, until the run's
    timeout. Each exit now turns to where the robot stands in the corridor."""
    path = tmp_path / "corridor-1m.json"
    path.write_text(json.dumps(corridor(1.0, rooms=3)))
    with Team(tmp_path, world=str(path)) as team:
        team.start()
        end = team.wait_end(150)
        print(f"\ncorridor 1 m: END {end.status} {end.unreachable} after {end.stages} stages")
        assert (end.status, end.unreachable) == ("complete", ())
        assert end.stages < 60


def test_a_corridor_that_door_discs_close_ends_instead_of_looping(tmp_path):
    """A 0.8 m corridor: at every door the disc leaves no room to pass, so a robot going
    along it drives into the door's vertex, leaves it backwards (the only exit that
    stands clear of the next door), sets off again and drives into it again: 1700 stages
    in 200 s until the run's timeout. That loop now counts as failures of the robot's
    edge and the run ends with what is left."""
    path = tmp_path / "corridor-0.8m.json"
    path.write_text(json.dumps(corridor(0.8, rooms=5, offset=0.9, extra=[("c2", 6.4, 3.4)])))
    with Team(tmp_path, world=str(path)) as team:
        team.start()
        end = team.wait_end(150)
        print(f"\ncorridor 0.8 m: END {end.status} {end.unreachable} after {end.stages} stages")
        assert end.status in ("complete", "unreachable") and end.stages < 150


def test_an_office_with_1_m_corridors_ends_with_what_its_doors_allow(tmp_path):
    """worldgen --corridor 1: a robot that found a door closed stood in its disc, half
    the corridor's width, for the rest of the run (the model has no way out of a closed
    door); a robot coming along timed out behind it three times and the team ended
    naming three sectors behind open doors. It now backs out of the door to its side."""
    path = tmp_path / "office-1m.json"
    subprocess.run([sys.executable, "-m", "shared.cli", "worldgen", "--rooms", "8", "--seed",
                    "702", "--robots", "3", "--corridor", "1", "-o", str(path)],
                   check=True, capture_output=True, cwd=ROOT)
    with Team(tmp_path, world=str(path), seed=91) as team:
        w = team.world
        truth = draw_doors(w, team.seed)
        logical = simulate(dataclasses.replace(w, doors=tuple(d for d in w.doors if truth[d.id])),
                           "event", robots=tuple(r.id for r in w.robots))
        team.start()
        end = team.wait_end(150)
        print(f"\noffice 1 m corridors: END {end.status} {end.unreachable} after {end.stages} "
              f"stages; logically {logical.status} {logical.unreachable}")
        assert not all(truth.values())  # a door drawn closed: robots try it and find it so
        assert (end.status, set(end.unreachable)) == (logical.status, set(logical.unreachable))
