"""Generated offices are valid world files, deterministic per seed, and office-like."""

from __future__ import annotations

import hashlib
import json
import math

import pytest

from shared.cli import main
from shared.core.model import INF, Model
from shared.core.worldfile import parse_world
from shared.core import worldgen
from shared.core.logsim import simulate
from shared.core.worldgen import (LAYOUTS, generate, generate_layout, rooms_for_vertices, to_json,
                                  vertex_count)


@pytest.mark.parametrize("rooms", [1, 2, 3, 5, 8, 13, 24, 40, 77])
def test_generated_offices_parse_for_many_seeds(rooms):
    for seed in range(6):
        for same in (False, True):
            w = generate(rooms, seed, robots=1 + seed % 8, same_sector=same, back_door=0.3)
            back = parse_world(json.dumps(to_json(w)), f"gen-{rooms}-{seed}")
            assert back.sectors == w.sectors and back.doors == w.doors and back.robots == w.robots
            assert sum(s.kind == "room" for s in w.sectors) == rooms


def test_about_1000_vertices():
    w = generate(rooms_for_vertices(1000), 3, robots=8, back_door=0.2)
    assert 850 <= vertex_count(w) <= 1150
    parse_world(json.dumps(to_json(w)), "big")
    d = Model(w).dist
    assert INF not in d.row(0)  # one connected office


def test_same_seed_same_world_other_seed_other_world():
    a = to_json(generate(20, 5, robots=4, back_door=0.2))
    assert a == to_json(generate(20, 5, robots=4, back_door=0.2))
    assert a != to_json(generate(20, 6, robots=4, back_door=0.2))


# sha256 of the sorted-key JSON of generated offices, as the generator of 11c571d^ made
# them (before the back-door option existed): (rooms, seed, robots, same_sector) -> digest
BEFORE_BACK_DOORS = {
    (20, 5, 4, False): "1c89575a0754416405f01f7a3665cac44714bf5091d713164493a108b040b3fc",
    (9, 11, 3, False): "61975adba272264c889dbcf6156af472ad62df91305b0260c37e1b163897b58d",
    (16, 11, 8, False): "eb79882da088570b6f1d3f13b4648da95c9e9833b9cf096201441ca073ce8d23",
    (7, 3, 4, True): "8d9886e396f6a94f0e881f325ad82ad9129748d563734685e98c5eda864f01e7",
    (48, 2, 3, False): "ca733e8025cafd73ae9da1b89f91bcbe7a21b7b050775272a71cf8ce717960f6",
}


def _digest(w) -> str:
    return hashlib.sha256(json.dumps(to_json(w), sort_keys=True).encode()).hexdigest()


def _changed_by_back_doors_off() -> list:
    """The cases whose office (back doors off, by default and explicitly) is not the one
    the generator made before the option existed."""
    bad = []
    for (rooms, seed, robots, same), digest in BEFORE_BACK_DOORS.items():
        for kw in ({}, {"back_door": 0.0}):
            if _digest(generate(rooms, seed, robots=robots, same_sector=same, **kw)) != digest:
                bad.append((rooms, seed, robots, same, kw))
    return bad


def test_default_generator_is_unchanged_by_back_doors_option():
    assert _changed_by_back_doors_off() == []
    # and the option does change the office when it is on
    assert _digest(generate(48, 2, robots=3, back_door=0.3)) != BEFORE_BACK_DOORS[(48, 2, 3, False)]


def test_the_back_doors_check_sees_a_generator_that_draws_when_the_option_is_off(monkeypatch):
    """Mutation check: a generator that takes one more random draw (as a back-door loop
    run with the option off would) no longer makes the offices of before."""
    import random

    class OneMoreDraw(random.Random):
        def __init__(self, seed=None):
            super().__init__(seed)
            self.random()

    monkeypatch.setattr(worldgen.random, "Random", OneMoreDraw)
    assert _changed_by_back_doors_off() != []


def test_office_features():
    w = generate(48, 2, robots=3, back_door=0.3)
    rooms = {s.id for s in w.sectors if s.kind == "room"}
    doors_per_room = {r: sum(r in d.sectors for d in w.doors) for r in rooms}
    assert max(doors_per_room.values()) >= 3  # corridor door, side door, back door
    assert any(d.open_probability <= 0.3 for d in w.doors)  # some doors rarely open
    assert any(s.clutter > 0 for s in w.sectors)
    assert sum(s.kind == "corridor" for s in w.sectors) >= 10
    back = [d for d in w.doors if set(d.sectors) <= rooms and abs(d.cy - round(d.cy)) < 1e-9
            and any(abs(d.cy - w.sector(d.sectors[0]).ymax) < 1e-9 for _ in [0])]
    assert back


def test_worldgen_command_writes_a_valid_file(tmp_path, capsys):
    out = tmp_path / "w.json"
    assert main(["worldgen", "--rooms", "7", "--seed", "3", "--robots", "4", "--same-sector",
                 "-o", str(out)]) == 0
    w = parse_world(out.read_text(), str(out))
    assert len(w.robots) == 4 and len({r.sector for r in w.robots}) == 1
    assert main(["world", "check", str(out)]) == 0
    assert main(["worldgen", "--rooms", "0", "--seed", "1", "-o", str(out)]) == 2
    assert main(["worldgen", "--vertices", "300", "--seed", "1", "-o", str(tmp_path / "v.json")]) == 0


# ---- other layouts --------------------------------------------------------

SHAPES = [x for x in LAYOUTS if x != "office"]


@pytest.mark.parametrize("layout", SHAPES)
@pytest.mark.parametrize("rooms", [1, 2, 5, 7, 12, 30])
def test_layouts_parse_and_every_sector_is_reachable(layout, rooms):
    for seed in range(4):
        for same in (False, True):
            w = generate_layout(layout, rooms, seed, robots=1 + seed * 3, same_sector=same)
            back = parse_world(json.dumps(to_json(w)), f"{layout}-{rooms}-{seed}")
            assert back.sectors == w.sectors and back.doors == w.doors and back.robots == w.robots
            assert back.links == w.links
            assert sum(s.kind == "room" for s in w.sectors) == rooms
            assert INF not in Model(w).dist.row(0)  # every sector joined, doors all open
            if same:
                assert len({r.sector for r in w.robots}) == 1


def test_layouts_are_fixed_by_their_seed():
    for layout in SHAPES:
        a = to_json(generate_layout(layout, 11, 4, robots=3))
        assert a == to_json(generate_layout(layout, 11, 4, robots=3))
        assert a != to_json(generate_layout(layout, 11, 5, robots=3))
    assert to_json(generate_layout("office", 20, 5, 4, back_door=0.2)) == to_json(
        generate(20, 5, robots=4, back_door=0.2))


def _door_graph(w):
    return [tuple(sorted(d.sectors)) for d in w.doors]


def test_layout_shapes():
    grid = generate_layout("grid", 16, 2, robots=2)
    assert not grid.links and all(s.kind == "room" for s in grid.sectors)
    assert len(grid.doors) > 15  # a spanning tree of 16 rooms, plus loops

    chain = generate_layout("chain", 9, 2, robots=2)
    ids = [s.id for s in chain.sectors]
    assert _door_graph(chain) == [tuple(sorted(p)) for p in zip(ids, ids[1:])]  # one path
    ys = [d.cy for d in chain.doors]  # zigzag: alternate ends of the walls
    assert all((a < chain.height / 2) != (b < chain.height / 2) for a, b in zip(ys, ys[1:]))

    for rooms, loop in ((5, False), (9, True)):
        comb = generate_layout("comb", rooms, 3, robots=2)
        kind = {s.id: s.kind for s in comb.sectors}
        for r in (s.id for s in comb.sectors if s.kind == "room"):
            assert any(r in d.sectors and "corridor" in {kind[x] for x in d.sectors}
                       for d in comb.doors)
        # a spine at each end joins the corridors into a loop past 6 rooms
        assert sum(kind[a] == kind[b] == "corridor" for a, b in comb.links) == 2 * rooms + 2 * loop

    hall = generate_layout("hall", 10, 1, robots=2)
    parts = [s for s in hall.sectors if s.kind == "corridor"]
    # 5 parts in each of two rows: linked along each row and across
    assert len(parts) == 10 and len(hall.links) == 4 + 4 + 5
    kind = {s.id: s.kind for s in hall.sectors}
    assert all(any(r.id in d.sectors and any(kind[x] == "corridor" for x in d.sectors)
                   for d in hall.doors) for r in hall.sectors if r.kind == "room")


@pytest.mark.parametrize("layout", SHAPES)
def test_a_logical_team_explores_every_layout(layout):
    w = generate_layout(layout, 9, 7, robots=3)
    run = simulate(w, "event", robots=tuple(r.id for r in w.robots))
    assert run.status == "complete" and set(run.visited) == {s.id for s in w.sectors}


def test_worldgen_command_layouts(tmp_path):
    out = tmp_path / "g.json"
    assert main(["worldgen", "--layout", "hall", "--rooms", "8", "--seed", "2", "--robots", "5",
                 "-o", str(out)]) == 0
    w = parse_world(out.read_text(), str(out))
    assert w.name == "hall-8r-s2" and len(w.robots) == 5 and len(w.links) > 0
    assert main(["world", "check", str(out)]) == 0
    for bad in (["--vertices", "40"], ["--rooms", "8", "--back-door", "0.5"]):
        assert main(["worldgen", "--layout", "grid", "--seed", "1", *bad, "-o", str(out)]) == 2
    with pytest.raises(SystemExit) as e:
        main(["worldgen", "--layout", "ring", "--rooms", "8", "--seed", "1", "-o", str(out)])
    assert e.value.code == 2
    # a world the format could not hold (wider than 10 km) is refused, not written
    for layout in ("chain", "comb"):
        assert main(["worldgen", "--layout", layout, "--rooms", "3000", "--seed", "1",
                     "-o", str(tmp_path / "long.json")]) == 2
    assert not (tmp_path / "long.json").exists()
    w = generate_layout("chain", 2000, 1, robots=1)
    parse_world(json.dumps(to_json(w)), "chain-2000")


@pytest.mark.parametrize("width", [1.0, 1.2, 1.5, 3.5])
def test_offices_with_narrow_or_wide_corridors_parse_and_a_logical_team_explores_them(width):
    for rooms, seed in ((5, 1), (14, 2), (30, 3)):
        w = generate(rooms, seed, robots=4, corridor=width)
        parse_world(json.dumps(to_json(w)), f"office-{width}")
        corridors = {s.id for s in w.sectors if s.kind == "corridor"}
        parts = [s for s in w.sectors if s.id in corridors and s.xmax - s.xmin == 4.0]
        assert parts and all(s.ymax - s.ymin == pytest.approx(width) for s in parts)
        assert w.height == pytest.approx(math.ceil(rooms / (2 * min(12, math.ceil(rooms / 2))))
                                         * (6.0 + width))
        assert simulate(w, "event", robots=tuple(r.id for r in w.robots)).status == "complete"


def test_worldgen_corridor_flag(tmp_path):
    out = tmp_path / "narrow.json"
    assert main(["worldgen", "--rooms", "9", "--seed", "4", "--corridor", "1.1",
                 "-o", str(out)]) == 0
    w = parse_world(out.read_text(), str(out))
    assert {round(s.ymax - s.ymin, 6) for s in w.sectors if s.kind == "corridor"
            and s.xmax - s.xmin == 4.0} == {1.1}
    for bad in (["--corridor", "0.9"], ["--corridor", "10.5"], ["--corridor", "nan"],
                ["--layout", "chain", "--corridor", "1.2"]):
        assert main(["worldgen", "--rooms", "9", "--seed", "4", *bad, "-o", str(out)]) == 2
