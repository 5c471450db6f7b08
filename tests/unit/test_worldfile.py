"""World files: bundled worlds load, malformed ones are rejected with a precise message."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import cli
from shared.core.world import Point, shared_wall
from shared.core.worldfile import (
    WorldError,
    WorldIssue,
    bundled_worlds,
    load_world,
    parse_world,
    resolve_world,
)

ROOT = Path(__file__).resolve().parents[2]
BAD = ROOT / "tests" / "data" / "bad_worlds"
TINY = ROOT / "shared" / "core" / "worlds" / "tiny.json"

# file -> (JSON path of the one issue, fragment of its problem text)
BAD_WORLDS: dict[str, tuple[str, str]] = {
    "syntax-error.json": ("line 4 column 17", "not valid JSON"),
    "empty.json": ("$", "is empty"),
    "top-level-array.json": ("$", "is an array of 1, not an object"),
    "binary.json": ("$", "is a binary file"),
    "not-utf8.json": ("$", "is not UTF-8 text (byte 0xe9"),
    "nan.json": ("$.doors[1].open_probability", "is NaN, not a number JSON allows"),
    "infinity.json": ("$.workspace.width", "is Infinity, not a number JSON allows"),
    "huge-number.json": ("$.workspace.height", "is 1e999, out of range"),
    "huge-integer.json": ("$.robots[1].id", "out of range"),
    "duplicate-key.json": ("$.name", "is given more than once"),
    "wrong-format.json": ("$.format", "is the string 'nashteam-map'"),
    "wrong-version.json": ("$.version", "is the number 2, this program reads version 1"),
    "version-boolean.json": ("$.version", "is the boolean true"),
    "missing-height.json": ("$.workspace.height", "is missing"),
    "missing-rect.json": ("$.sectors[2].rect", "is missing"),
    "wrong-type-clutter.json": ("$.sectors[0].clutter", "is the string '0.2', not a number"),
    "wrong-type-sectors.json": ("$.sectors", "is an object, not an array"),
    "unknown-field.json": ("$.sectors[0].colour", "is not a known field"),
    "bad-id.json": ("$.sectors[0].id", "id 'Room 1' is not 1-64 characters of [a-z0-9_-]"),
    "duplicate-sector-id.json": ("$.sectors[1].id", "sector id 'r1' is already used by $.sectors[0]"),
    "door-id-used-by-sector.json": ("$.doors[0].id", "id 'c1' is already used by $.sectors[2]"),
    "duplicate-door-id.json": ("$.doors[2].id", "door id 'd1-3' is already used by $.doors[0]"),
    "overlapping-sectors.json": ("$.sectors[1].rect", "sector 'r2' overlaps sector 'r1'"),
    "sector-outside-workspace.json": ("$.sectors[3].rect", "leaves the 8 x 6 m workspace"),
    "inverted-rect.json": ("$.sectors[0].rect", "[4, 2, 0, 6] is empty or inverted"),
    "sector-too-narrow.json": ("$.sectors[2].rect", "too narrow for a robot of 0.55 m"),
    "negative-clutter.json": ("$.sectors[0].clutter", "is -0.1"),
    "door-not-on-wall.json": ("$.doors[0].centre", "(2, 2.3) is not on the wall 'r1' and 'c1' share"),
    "door-between-non-touching.json": ("$.doors[0].sectors", "sectors 'r1' and 'c2' share no wall"),
    "door-unknown-sector.json": ("$.doors[0].sectors[1]", "unknown sector 'c9'"),
    "door-to-itself.json": ("$.doors[0].sectors", "joins 'r1' to itself"),
    "door-radius-too-large.json": ("$.doors[0].radius", "does not fit on its wall"),
    "door-radius-negative.json": ("$.doors[0].radius", "is -0.5"),
    "door-pokes-through-sector.json": ("$.doors[0].radius", "pokes through sector 'c1'"),
    "probability-zero.json": ("$.doors[1].open_probability", "is 0"),
    "probability-too-large.json": ("$.doors[1].open_probability", "is 1.5"),
    "overlapping-doors.json": ("$.doors[3].centre", "door 'd1-2b' overlaps door 'd1-2'"),
    "robot-larger-than-door.json": ("$.doors[2].radius", "too narrow for a robot of 0.92 m"),
    "robot-larger-than-default-door.json": ("$.parameters.robot_diameter",
                                            "a robot of 1.2 m does not pass a door of radius 0.5 m"),
    "link-without-shared-wall.json": ("$.links[0]", "sectors 'c1' and 'r2' share no wall"),
    "link-names-door.json": ("$.links[0][1]", "'d1-3' is a door, not a sector"),
    "duplicate-link.json": ("$.links[1]", "repeats the link of $.links[0]"),
    "unknown-start-sector.json": ("$.robots[0].start", "'r9' is not a sector id"),
    "start-outside-sector.json": ("$.robots[1].position", "(6.5, 1) is outside sector 'r2'"),
    "start-in-door.json": ("$.robots[1].position", "inside the disc of door 'd2-4'"),
    "start-crosses-sector-edge.json": ("$.robots[1].position", "crosses the edge of sector 'r2'"),
    "robots-overlap.json": ("$.robots[1].position", "robot 2 at (2.3, 1) overlaps robot 1"),
    "duplicate-robot-id.json": ("$.robots[1].id", "robot id 1 is already used by $.robots[0]"),
    "robot-id-string.json": ("$.robots[0].id", "is the string 'one', not an integer"),
    "no-robots.json": ("$.robots", "is empty"),
    "goal-names-door.json": ("$.goal[1]", "'d1-2' is a door, not a sector"),
    "goal-unknown-sector.json": ("$.goal[1]", "'r7' is not a sector id"),
    "goal-empty.json": ("$.goal", "is an array of 0"),
}

OK_LINE = re.compile(r"^ok (\S.*): (\d+) sectors, (\d+) doors, (\d+) links, (\d+) robots, goal \S+$")


def _tiny() -> dict:
    return json.loads(TINY.read_text(encoding="utf-8"))


def _issues(doc: dict) -> list[WorldIssue]:
    with pytest.raises(WorldError) as e:
        parse_world(json.dumps(doc), "t.json")
    return e.value.issues


# ---- good worlds -------------------------------------------------------------


def test_the_bundled_worlds_include_tiny_office_large_and_paper_office():
    assert {"tiny", "office-large", "paper-office"} <= set(bundled_worlds())


@pytest.mark.parametrize("name", bundled_worlds())
def test_every_bundled_world_loads(name):
    w = load_world(name)
    assert w.name == name
    assert w.sectors and w.robots and w.goal
    assert len({r.sector for r in w.robots}) == len(w.robots), "robots start in distinct sectors"


def test_a_bundled_world_loads_by_path_too():
    assert load_world(str(TINY)) == load_world("tiny")


def test_tiny_applies_the_documented_defaults():
    w = load_world("tiny")
    assert [s.id for s in w.sectors] == ["r1", "r2", "c1", "c2"]  # file order
    assert [d.id for d in w.doors] == ["d1-3", "d2-4", "d1-2"]
    assert w.goal == ("r1", "r2", "c1", "c2")  # goal omitted: all sectors, file order
    r1 = w.robots[0]
    assert (r1.id, r1.sector, r1.position) == (1, "c1", Point(2.0, 1.0))  # centre of c1
    assert w.door("d1-3").radius == w.door("d2-4").radius == 0.5  # parameters.door_radius
    assert w.door("d1-2").radius == 0.45
    assert w.sector("c1").clutter == 0.0 and w.sector("c1").kind == "corridor"
    assert w.links == (("c1", "c2"),)


def test_office_large_is_a_realistic_office():
    w = load_world("office-large")
    assert 25 <= len(w.sectors) <= 40
    assert 4 <= len(w.robots) <= 6
    corridors = [s for s in w.sectors if s.kind == "corridor"]
    assert len(corridors) >= 4 and all(shared_wall(w.sector(a), w.sector(b)) for a, b in w.links)
    assert {s for ln in w.links for s in ln} <= {s.id for s in corridors}
    doors_of = {s.id: sum(s.id in d.sectors for d in w.doors) for s in w.sectors}
    assert sum(1 for s in w.sectors if s.kind == "room" and doors_of[s.id] >= 2) >= 3
    assert all(doors_of[s.id] >= 1 for s in w.sectors if s.kind == "room")
    assert min(d.open_probability for d in w.doors) < 0.5
    assert sum(1 for s in w.sectors if s.clutter > 0) >= 5
    assert set(w.goal) == {s.id for s in w.sectors}


def test_an_unreachable_goal_sector_is_a_legal_world():
    doc = _tiny()
    doc["doors"] = [d for d in doc["doors"] if "r1" not in d["sectors"]]
    w = parse_world(json.dumps(doc))
    assert "r1" in w.goal


def test_an_explicit_goal_is_kept_in_file_order():
    doc = _tiny()
    doc["goal"] = ["c2", "r1"]
    assert parse_world(json.dumps(doc)).goal == ("r1", "c2")


def test_the_minimal_example_of_the_format_document_is_valid():
    text = (ROOT / "docs" / "world-format.md").read_text(encoding="utf-8")
    example = text.split("## Minimal example", 1)[1].split("```json", 1)[1].split("```", 1)[0]
    w = parse_world(example, "world-format.md")
    assert (w.name, w.goal, w.robots[0].position) == ("two-rooms", ("r1", "r2"), Point(1.5, 1.5))
    assert w.doors[0].radius == 0.5


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "bom.json"
    p.write_bytes(b"\xef\xbb\xbf" + TINY.read_bytes())
    assert load_world(str(p)).name == "tiny"


# ---- bad worlds --------------------------------------------------------------


def test_there_are_at_least_twenty_bad_worlds_and_each_has_an_expectation():
    files = sorted(p.name for p in BAD.iterdir())
    assert len(files) >= 20
    assert files == sorted(BAD_WORLDS)


@pytest.mark.parametrize("name", sorted(BAD_WORLDS))
def test_each_bad_world_is_rejected_with_its_own_message(name):
    path, fragment = BAD_WORLDS[name]
    with pytest.raises(WorldError) as e:
        load_world(str(BAD / name))
    issues = e.value.issues
    assert [(i.path, fragment in i.problem) for i in issues] == [(path, True)], issues
    issue = issues[0]
    assert issue.file == str(BAD / name) and issue.fix
    assert str(issue) == f"{BAD / name}: {path}: {issue.problem}; {issue.fix}"


def test_several_problems_are_all_reported():
    doc = _tiny()
    doc["doors"][0]["open_probability"] = 0
    doc["doors"][1]["centre"] = [6.0, 2.5]
    doc["links"] = [["c1", "r2"]]
    doc["robots"][0]["start"] = "d1-3"
    doc["goal"] = ["r9"]
    assert [i.path for i in _issues(doc)] == [
        "$.doors[0].open_probability", "$.doors[1].centre", "$.links[0]", "$.robots[0].start",
        "$.goal[0]"]


@pytest.mark.parametrize("bad", ["r1\n", "", "a" * 65, "r.1", "r/1", "r 1", "R1"])
def test_an_id_outside_the_key_alphabet_is_rejected(bad):
    doc = _tiny()
    doc["sectors"][0]["id"] = bad
    assert [i.path for i in _issues(doc)] == ["$.sectors[0].id"]


def test_a_missing_section_is_reported_once_not_field_by_field():
    doc = _tiny()
    del doc["parameters"]
    assert [(i.path, i.problem) for i in _issues(doc)] == [("$.parameters", "is missing")]


def test_nan_anywhere_is_rejected_at_its_path():
    doc = _tiny()
    doc["robots"][1]["position"] = "@"
    text = json.dumps(doc).replace('"@"', "[NaN, -Infinity]")
    with pytest.raises(WorldError) as e:
        parse_world(text, "t.json")
    assert [i.path for i in e.value.issues] == ["$.robots[1].position[0]", "$.robots[1].position[1]"]


def test_a_deeply_nested_file_is_rejected():
    with pytest.raises(WorldError) as e:
        parse_world("[" * 100_000 + "]" * 100_000, "deep.json")
    assert e.value.issues[0].problem == "is nested too deeply"


def test_a_directory_is_not_a_world(tmp_path):
    with pytest.raises(WorldError) as e:
        load_world(str(tmp_path))
    assert e.value.issues[0].problem == "is a directory, not a world file"


def test_an_unknown_name_lists_the_bundled_worlds():
    with pytest.raises(WorldError) as e:
        resolve_world("no-such-world")
    issue = e.value.issues[0]
    assert issue.problem == "no such bundled world or file" and "paper-office" in issue.fix


def test_a_missing_file_says_so(tmp_path):
    with pytest.raises(WorldError) as e:
        load_world(str(tmp_path / "gone.json"))
    assert e.value.issues[0].problem == "file not found"


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 10) | st.integers() | st.floats(-20, 20)
    | st.floats() | st.sampled_from(
        ["r1", "c1", "d1-3", "all", "", "R1"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["id", "rect", "centre", "x"]), inner, max_size=3),
    max_leaves=6)


def _leaves(v, path=()):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _leaves(x, path + (k,))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from _leaves(x, path + (i,))
    yield path


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_mutation_of_a_good_world_loads_or_raises_world_error(data):
    base = _tiny()
    paths = list(_leaves(base))
    doc = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        value = data.draw(_JSON)
        if not path:
            doc = value
            break
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            parent[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        parse_world(json.dumps(doc), "fuzz.json")
    except WorldError as e:
        assert e.issues and all(i.path.startswith("$") for i in e.issues)


# ---- the command -------------------------------------------------------------


def test_check_prints_one_ok_line_per_good_world(capsys):
    assert cli.main(["world", "check", "tiny", str(TINY), "office-large"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [OK_LINE.match(ln).group(2, 3, 4, 5) for ln in lines] == [
        ("4", "3", "1", "2"), ("4", "3", "1", "2"), ("28", "29", "6", "5")]
    assert lines[0] == "ok tiny (bundled): 4 sectors, 3 doors, 1 links, 2 robots, goal all"


def test_check_reports_every_invalid_world_and_exits_2(capsys):
    names = [str(BAD / "nan.json"), "tiny", str(BAD / "goal-names-door.json")]
    assert cli.main(["world", "check", *names]) == 2
    out, err = capsys.readouterr()
    assert out.startswith("ok tiny (bundled):")
    lines = err.splitlines()
    assert lines[0].startswith(f"{names[0]}: $.doors[1].open_probability: is NaN")
    assert lines[1].startswith(f"{names[2]}: $.goal[1]: 'd1-2' is a door, not a sector; ")
    assert lines[2] == "nashteam world check: 2 of 3 worlds invalid"


def test_list_prints_every_bundled_world(capsys):
    assert cli.main(["world", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == bundled_worlds()
    assert all("sectors" in ln and "robots" in ln for ln in lines)


def _nashteam(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shared.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=30)


def test_check_as_a_process_rejects_every_bad_world_without_a_traceback(tmp_path):
    files = [str(BAD / n) for n in sorted(BAD_WORLDS)] + [str(tmp_path), str(tmp_path / "nope")]
    r = _nashteam("world", "check", *files)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stdout == ""
    for f in files:
        assert re.search(rf"^{re.escape(f)}: (\$|line \d+ column \d+)", r.stderr, re.M), f


def test_check_as_a_process_accepts_a_good_world():
    r = _nashteam("world", "check", str(TINY))
    assert (r.returncode, r.stderr) == (0, "")
    assert OK_LINE.match(r.stdout.strip())
