"""Stage inputs: canonical encoding round-trips, digests are stable, garbage is rejected."""

from __future__ import annotations

import dataclasses
import hashlib

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core.stage import SCHEMA, Member, StageInput, solution_digest, world_digest
from shared.core.worldfile import load_world
from tests.table1 import ROWS

PAPER = load_world("paper-office")

# observed on the reference implementation; a change to the encoding, to the world digest
# or to the paper office's planning content changes these
PAPER_WORLD_DIGEST = "8bd71b06268de6f8c3f108897f132c77c2b781d352a7c4ada489f7d68aa39691"
PAPER_STAGE1_DIGEST = "2dcb77ca063082d7a29ef17acbe009e18189454bddd3a169b5200cbd1e78a834"
PAPER_STAGE1_SOLUTION = "a2919a40614255a3f04518c61be1f538a5b11fa65a0b7c7567be994109ac0172"

SMALL = StageInput(team="t", epoch=2, stage=7, world="w", members=(
    Member(1, "s1", 1_500_000, -2), Member(4, "d2", 0, 70_000_000)), visited=("s1",),
    goal=("s1", "s2"), beliefs=(("d2", 250_000),))
# msgpack array of 12: [1, "t", 2, 7, "w", [[1,"s1",1500000,-2],[4,"d2",0,70000000]],
#                      ["s1"], ["s1","s2"], [["d2",250000]], "team", "physical", "game"]
SMALL_HEX = ("9c01a17402 07a177 92 9401a27331ce0016e360fe 9404a2643200ce042c1d80"
             " 91a27331 92a27331a27332 9192a26432ce0003d090"
             " a47465616d a8706879736963616c a467616d65").replace(" ", "")


def test_small_stage_has_the_documented_canonical_bytes():
    assert SMALL.encode().hex() == SMALL_HEX
    assert SMALL.digest() == hashlib.sha256(bytes.fromhex(SMALL_HEX)).hexdigest()


def test_paper_office_stage1_digest_is_stable():
    s = StageInput.initial(PAPER)
    assert world_digest(PAPER) == PAPER_WORLD_DIGEST
    assert s.digest() == PAPER_STAGE1_DIGEST
    assert StageInput.initial(load_world("paper-office")).digest() == PAPER_STAGE1_DIGEST


def test_paper_office_stage1_solution_digest_is_stable():
    from shared.core.planners import Planner

    plan = Planner(PAPER).plan(StageInput.initial(PAPER))
    assert plan.labels == tuple(ROWS[0])
    assert plan.solution_digest == PAPER_STAGE1_SOLUTION
    assert plan.solution_digest == solution_digest(PAPER_STAGE1_DIGEST, plan.robots, plan.labels)


def test_initial_stage_holds_the_starts():
    s = StageInput.initial(PAPER)
    assert [(m.robot, m.vertex, m.x_um, m.y_um) for m in s.members] == [
        (1, "s4", 9_250_000, 8_250_000), (2, "s9", 12_750_000, 9_000_000),
        (3, "s2", 4_000_000, 8_250_000)]
    assert s.visited == ("s2", "s4", "s9")
    assert len(s.goal) == 12 and ("d3-6", 200_000) in s.beliefs


def test_round_trip_of_the_initial_stage():
    s = StageInput.initial(PAPER)
    t = StageInput.decode(s.encode())
    assert t == s and t.digest() == s.digest() and t.encode() == s.encode()


ids = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-", min_size=1, max_size=8)
i64 = st.integers(-(2**62), 2**62)


@st.composite
def stage_inputs(draw):
    robots = sorted(draw(st.sets(st.integers(1, 1_000_000), max_size=6)))
    members = tuple(Member(r, draw(ids), draw(i64), draw(i64)) for r in robots)
    return StageInput(
        team=draw(ids), epoch=draw(st.integers(0, 2**40)), stage=draw(st.integers(0, 2**40)),
        world=draw(st.text(max_size=70)), members=members,
        visited=tuple(draw(st.lists(ids, max_size=6))), goal=tuple(draw(st.lists(ids, max_size=6))),
        beliefs=tuple((draw(ids), draw(st.integers(0, 1_000_000)))
                      for _ in range(draw(st.integers(0, 5)))),
        game=draw(st.sampled_from(["team", "selfish"])),
        energy=draw(st.sampled_from(["physical", "graph"])), planner=draw(ids))


@settings(max_examples=200)
@given(stage_inputs())
def test_encoding_round_trips(s):
    data = s.encode()
    t = StageInput.decode(data)
    assert t == s
    assert t.encode() == data
    assert t.digest() == s.digest() == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize("change", [
    {"stage": 8}, {"epoch": 3}, {"team": "u"}, {"world": "x"}, {"visited": ()},
    {"goal": ("s1",)}, {"beliefs": (("d2", 250_001),)}, {"game": "selfish"},
    {"energy": "graph"}, {"planner": "other"},
    {"members": (Member(1, "s1", 1_500_001, -2), Member(4, "d2", 0, 70_000_000))},
    {"members": (Member(1, "s2", 1_500_000, -2), Member(4, "d2", 0, 70_000_000))},
])
def test_every_field_changes_the_digest(change):
    fields = {f.name: getattr(SMALL, f.name) for f in dataclasses.fields(StageInput)
              if not f.name.startswith("_")}
    fields.update(change)
    assert StageInput(**fields).digest() != SMALL.digest()


def test_replace_does_not_reuse_a_stale_digest():
    s = StageInput.initial(PAPER)
    s.digest()
    t = dataclasses.replace(s, stage=2)
    assert t.encode() != s.encode()
    assert t.digest() == hashlib.sha256(t.encode()).hexdigest()


def test_a_stage_is_encoded_once_and_digested_from_those_bytes():
    s = StageInput.initial(PAPER)
    assert s.encode() is s.encode()  # one encoding, whoever asks (log, digest, message)
    assert s.encode() == msgpack.packb(s.astuple(), use_bin_type=True)
    t = StageInput.decode(s.encode())
    assert t.digest() == s.digest() == hashlib.sha256(s.encode()).hexdigest()
    assert t == s and t.encode() is not s.encode()


def test_positions_are_quantised_to_micrometres():
    m = Member.at(1, "s1", (1.0000004, 2.0000006))
    assert (m.x_um, m.y_um) == (1_000_000, 2_000_001)
    assert Member.at(1, "s1", m.position) == m


def test_members_must_be_sorted_and_unique():
    with pytest.raises(ValueError):
        dataclasses.replace(SMALL, members=SMALL.members[::-1])
    with pytest.raises(ValueError):
        dataclasses.replace(SMALL, members=(SMALL.members[0], SMALL.members[0]))


def _raw(**change) -> bytes:
    t = SMALL.astuple()
    names = ["schema", "team", "epoch", "stage", "world", "members", "visited", "goal",
             "beliefs", "game", "energy", "planner"]
    for k, v in change.items():
        t[names.index(k)] = v
    return msgpack.packb(t, use_bin_type=True)


@pytest.mark.parametrize("data", [
    b"", b"\xc1", b"garbage", b"\x93\x01\x02",  # not msgpack / too short
    msgpack.packb({"v": 1}), msgpack.packb([SCHEMA] * 12), msgpack.packb(SMALL.astuple()[:11]),
    msgpack.packb(SMALL.astuple() + [0]),
    _raw(schema=2), _raw(schema=0), _raw(schema="1"),
    _raw(team=5), _raw(world=None), _raw(epoch=-1), _raw(stage=-1), _raw(stage=1.0),
    _raw(stage=True), _raw(members=[[1, "s1", 1.5, 0]]), _raw(members=[[1, "s1", 0]]),
    _raw(members=[["1", "s1", 0, 0]]), _raw(members=[[2, "a", 0, 0], [1, "b", 0, 0]]),
    _raw(members=[[1, "a", 0, 0], [1, "b", 0, 0]]), _raw(members="x"),
    _raw(visited=[1]), _raw(goal="s1"), _raw(beliefs=[["d2", 1_000_001]]),
    _raw(beliefs=[["d2", -1]]), _raw(beliefs=[["d2"]]), _raw(beliefs=[[3, 5]]),
    _raw(game=None), _raw(energy=1), _raw(planner=[]),
    SMALL.encode() + b"\x00",  # trailing bytes
])
def test_decode_rejects_garbage_and_wrong_schema(data):
    with pytest.raises(ValueError):
        StageInput.decode(data)


@pytest.mark.parametrize("schema", [True, 1.0])
def test_decode_rejects_a_schema_of_the_wrong_type(schema):
    with pytest.raises(ValueError):
        StageInput.decode(_raw(schema=schema))


@settings(max_examples=300)
@given(st.binary(max_size=200))
def test_decode_of_random_bytes_raises_only_value_error(data):
    try:
        s = StageInput.decode(data)
    except ValueError:
        return
    assert StageInput.decode(s.encode()) == s


@settings(max_examples=200)
@given(st.lists(st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=False),
                          st.text(max_size=4), st.lists(st.integers(0, 3), max_size=4),
                          st.lists(st.lists(st.one_of(st.integers(0, 9), st.text(max_size=2)),
                                            max_size=4), max_size=3)),
                min_size=12, max_size=12))
def test_decode_of_random_documents_raises_only_value_error(doc):
    doc[0] = SCHEMA
    try:
        StageInput.decode(msgpack.packb(doc, use_bin_type=True))
    except ValueError:
        pass
