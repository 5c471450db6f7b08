"""Generated offices are valid world files, deterministic per seed, and office-like."""

from __future__ import annotations

import json

import pytest

from shared.cli import main
from shared.core.model import INF, Model
from shared.core.worldfile import parse_world
from shared.core.worldgen import generate, rooms_for_vertices, to_json, vertex_count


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
    assert (d[0] != INF).all()  # one connected office


def test_same_seed_same_world_other_seed_other_world():
    a = to_json(generate(20, 5, robots=4, back_door=0.2))
    assert a == to_json(generate(20, 5, robots=4, back_door=0.2))
    assert a != to_json(generate(20, 6, robots=4, back_door=0.2))


def test_default_generator_is_unchanged_by_back_doors_option():
    assert to_json(generate(20, 5, robots=4)) == to_json(generate(20, 5, robots=4, back_door=0.0))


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
