"""Where a TraverseDoor ends (`shared.core.contention.exit_point`) in narrow sectors:
a robot that leaves a door must stand in the sector, clear of its walls and outside
every other door's disc, or the localisation puts it in that door (a robot shuttling
between two doors facing each other across a 1 m corridor, stage after stage)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from shared.core.contention import (DISC_CLEAR, EXIT_BEYOND, WALL_CLEAR, edge_failures, exit_point,
                                    standable)
from shared.core.model import Model
from shared.core.quant import qpos
from shared.core.stage import Body, StageInput
from shared.core.worldfile import load_world, parse_world
from shared.core.worldgen import generate, generate_layout


def corridor(width: float, rooms: int = 3, offset: float = 0.0, extra=()) -> dict:
    """Rooms 3 x 3 m south and north of a corridor `width` m wide, one corridor part
    per room pair (linked), each room's door at its middle; the north doors shifted
    east by `offset` m. Robots in the first south and the last north room, then one at
    each (sector, x, y) of `extra`."""
    secs, doors, links = [], [], []
    north = 3.0 + width
    for i in range(rooms):
        x0 = 3.0 * i
        for sid, y0, y1 in ((f"s{i}", 0.0, 3.0), (f"c{i}", 3.0, north),
                            (f"n{i}", north, north + 3.0)):
            secs.append({"id": sid, "kind": "corridor" if sid[0] == "c" else "room",
                         "rect": [x0, y0, x0 + 3.0, y1]})
        doors.append({"id": f"ds{i}", "centre": [x0 + 1.5, 3.0], "open_probability": 1.0,
                      "sectors": [f"s{i}", f"c{i}"]})
        doors.append({"id": f"dn{i}", "centre": [x0 + 1.5 + offset, north], "open_probability": 1.0,
                      "sectors": [f"n{i}", f"c{i}"]})
        if i:
            links.append([f"c{i - 1}", f"c{i}"])
    return {"format": "nashteam-world", "version": 1, "name": f"corridor-{width:g}m",
            "workspace": {"width": 3.0 * rooms, "height": north + 3.0},
            "parameters": {"a": 3.0, "R": 20.0, "door_radius": 0.5, "robot_diameter": 0.55,
                           "portal_clearance": 0.5},
            "sectors": secs, "doors": doors, "links": links,
            "robots": [{"id": 1, "start": "s0"}, {"id": 2, "start": f"n{rooms - 1}"}]
            + [{"id": 3 + k, "start": sid, "position": [x, y]}
               for k, (sid, x, y) in enumerate(extra)]}


def exits(world):
    m = Model(world)
    for j, d in enumerate(world.doors):
        for sid in d.sectors:
            dv, sv = m.n_sectors + j, m.index[sid]
            yield m, d, dv, sv, exit_point(m, dv, sv, ())


def test_where_the_straight_exit_stands_every_exit_is_it_unchanged():
    worlds = [load_world(n) for n in ("paper-office", "office-large", "tiny")]
    worlds += [generate(20, s, 4) for s in (1, 2)]
    worlds += [generate_layout(k, 9, 3, 3) for k in ("grid", "chain", "comb", "hall")]
    for w in worlds:
        for m, d, dv, sv, p in exits(w):
            ex, ey = m.exit_point(dv, sv)
            k = (d.radius + EXIT_BEYOND) / d.radius
            straight = (d.cx + (ex - d.cx) * k, d.cy + (ey - d.cy) * k)
            assert standable(m, sv, dv, *straight), (w.name, d.id, w.sector(m.ids[sv]).id)
            assert p == straight, (w.name, d.id, m.ids[sv], p, straight)


@pytest.mark.parametrize("width, offset", [(1.0, 0.0), (1.2, 0.0), (0.8, 0.9), (1.0, 0.9)])
def test_in_a_narrow_corridor_every_exit_is_a_place_in_the_sector(width, offset):
    """Doors facing each other across a 1 m corridor, or a corridor shallower than the
    straight exit: the exit into the corridor turns off the door's normal to where the
    robot stands; the exits into the rooms stay straight."""
    w = parse_world(json.dumps(corridor(width, offset=offset)))
    rad = w.params.robot_diameter / 2
    for m, d, dv, sv, p in exits(w):
        s = m.sectors[sv]
        if p is None:  # the last north door, shifted towards the corridor's closed end
            assert offset and d.id == "dn2" and s.id == "c2"
            continue
        assert m.localise(p, dv) == sv  # past its own door's hysteresis, in the sector
        assert m.localise(p, None) == sv  # and in no other door
        assert s.ymin + rad + WALL_CLEAR <= p[1] <= s.ymax - rad - WALL_CLEAR
        assert s.xmin < p[0] < s.xmax
        for other in w.doors:
            if other is not d:
                assert math.hypot(p[0] - other.cx, p[1] - other.cy) >= other.radius + DISC_CLEAR
        assert math.isclose(math.hypot(p[0] - d.cx, p[1] - d.cy), d.radius + EXIT_BEYOND)
        turned = abs(p[0] - d.cx) > 1e-9
        assert turned == (s.kind == "corridor"), (d.id, s.id, p)


def test_a_straight_exit_into_a_door_facing_it_would_put_the_robot_in_that_door():
    """Why the exit turns: 0.22 m past the disc of a door across a 1 m corridor is inside
    the facing door's disc."""
    w = parse_world(json.dumps(corridor(1.0)))
    m = Model(w)
    ds0, c0, dn0 = (m.index[v] for v in ("ds0", "c0", "dn0"))
    d = m.door_of(ds0)
    straight = (d.cx, d.cy + d.radius + EXIT_BEYOND)
    assert m.localise(straight, None) == dn0
    assert not standable(m, c0, ds0, *straight)
    p = exit_point(m, ds0, c0, ())
    assert m.localise(p, None) == c0


def test_an_exit_moves_past_a_body_and_is_none_once_bodies_fill_every_place():
    w = parse_world(json.dumps(corridor(1.0)))
    m = Model(w)
    ds0, c0 = m.index["ds0"], m.index["c0"]
    bodies = []
    for _ in range(30):  # 9 slides and 16 turns at most
        p = exit_point(m, ds0, c0, bodies)
        if p is None:
            break
        assert all(math.hypot(p[0] - b[0], p[1] - b[1]) >= w.params.robot_diameter for b in bodies)
        bodies.append(p)
    assert p is None and len(bodies) >= 2  # places on both sides of the facing door
    assert min(b[0] for b in bodies) < 1.5 < max(b[0] for b in bodies)


def test_a_robot_leaves_a_door_it_ran_into_on_its_way_on_where_the_straight_exit_fails():
    """`toward` (the controller's last goal): in a 1 m corridor the exit of a door is the
    one nearest where the robot was going, on either side of the facing door; where the
    straight exit stands (a 2 m corridor), it is that one whatever the robot's way."""
    for width, turns in ((1.0, True), (2.0, False)):
        w = parse_world(json.dumps(corridor(width)))
        m = Model(w)
        ds1, c1 = m.index["ds1"], m.index["c1"]
        d = m.door_of(ds1)
        first = exit_point(m, ds1, c1, ())
        east = exit_point(m, ds1, c1, (), toward=(8.0, 3.5))
        west = exit_point(m, ds1, c1, (), toward=(1.0, 3.5))
        if turns:
            assert west[0] < d.cx < east[0]
            assert all(standable(m, c1, ds1, *p) for p in (first, east, west))
        else:
            assert first == east == west
            assert first == pytest.approx((d.cx, d.cy + d.radius + EXIT_BEYOND))


def test_where_the_straight_exit_stands_a_body_on_the_exit_still_closes_the_door():
    """The turns are for sectors with no room straight on, not a way round bodies: in the
    paper office a body on a door's exit blocks both directions between the door and
    that sector, as it did before the turns (the edge is left out, not tried and timed
    out round a body the controller must keep 0.65 m from)."""
    w = load_world("paper-office")
    m = Model(w)
    first = StageInput.initial(w)
    for j, d in enumerate(w.doors):
        for sid in d.sectors:
            p = exit_point(m, m.n_sectors + j, m.index[sid], ())
            others = [r.id for r in w.robots][1:]
            stage = dataclasses.replace(first, members=first.members[:1],
                                        bodies=(Body(others[0], qpos(p[0]), qpos(p[1])),))
            blocked = {(a, b) for a, b, _ in edge_failures(w, stage, m)}
            assert {(d.id, sid), (sid, d.id)} <= blocked, (d.id, sid)
