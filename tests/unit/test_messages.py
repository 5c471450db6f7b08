"""Wire messages: any payload decodes to its message or raises DecodeError, nothing else
(a malformed sample is dropped and counted, never a crash)."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.wire import messages as M
from shared.wire.messages import DecodeError, decode, encode

KINDS = [M.Pose, M.Scan, M.Cmd, M.Clock, M.Ack, M.DoorState, M.Control, M.Stage, M.End,
         M.Status, M.Event, M.Beat, M.Held]

_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats()
    | st.text(max_size=8) | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner,
                                                                 max_size=4),
    max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(KINDS),
       extra=st.dictionaries(st.text(max_size=6) | st.binary(max_size=6), _values, max_size=5))
def test_any_map_decodes_or_raises_decode_error(kind, extra):
    d = {"v": M.SCHEMA, "kind": kind.KIND, "sender": "1", **extra}
    try:
        decode(msgpack.packb(d, use_bin_type=True), kind)
    except DecodeError:
        pass


def test_unknown_fields_of_str_and_bytes_keys_are_a_decode_error():
    """msgpack map keys may be bytes: mixed with str they have no order (a TypeError used
    to escape decode and end the process that read the sample)."""
    ev = M.Event("1", 1, 1, 1, "done", "s1", 0, 0)
    d = msgpack.unpackb(encode(ev), raw=False)
    d.update({"a": 1, b"b": 2})
    with pytest.raises(DecodeError, match=r"unknown fields \['a', \"b'b'\"\]"):
        decode(msgpack.packb(d, use_bin_type=True), M.Event)


def test_held_names_distinct_sorted_robots():
    assert decode(encode(M.Held("worldsim", 3, (1, 4))), M.Held).robots == (1, 4)
    for robots in ((), (2, 1), (1, 1), (0,)):
        with pytest.raises(DecodeError):
            decode(encode(M.Held("worldsim", 3, robots)), M.Held)
    assert decode(encode(M.Cmd("2", 2, 5, 0.0, 0.0, hold=True)), M.Cmd).hold
