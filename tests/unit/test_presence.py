"""Presence: a member counts while its token lives and it beats (shared.wire.auth)."""

from __future__ import annotations

from shared.wire import keys
from shared.wire.auth import Presence, owner_of, token_nonce
from shared.wire.messages import Beat, DecodeError, decode, encode

import pytest


def test_a_member_with_a_live_token_that_stops_beating_is_gone_until_it_beats_again():
    p = Presence(lease=5.0)
    assert p.put("2", "k/2/aa-t", "aa", now=0.0) and "2" in p
    assert p.beat("2", "aa", 0, now=0.5) == "ok"
    assert p.expire(now=5.4) == [] and "2" in p  # within the lease of the last beat
    assert p.expire(now=5.6) == ["2"] and "2" not in p
    assert p.expire(now=9.0) == []  # reported once
    assert p.beat("2", "aa", 0, now=9.1) == "beat_replayed"  # an old beat again
    assert p.beat("2", "bb", 7, now=9.2) == "beat_other_token"  # another token's
    assert "2" not in p
    assert p.beat("2", "aa", 1, now=9.3) == "back" and "2" in p


def test_a_new_token_gets_a_lease_of_grace_and_binds_the_beats_to_its_nonce():
    p = Presence(lease=5.0)
    assert p.beat("3", "aa", 0, now=0.0) == "early"  # a beat may overtake its token
    p.put("3", "k/3/aa-t", "aa", now=1.0)
    assert p.expire(now=5.9) == []
    assert p.beat("3", "aa", 4, now=2.0) == "ok"
    # a restarted process: a new token (new nonce) replaces the old, its seq starts anew
    assert not p.put("3", "k/3/cc-t", "cc", now=3.0)  # present all along
    assert p.beat("3", "aa", 5, now=3.1) == "beat_other_token"
    assert p.beat("3", "cc", 0, now=3.2) == "ok"
    assert not p.delete("3", "k/3/aa-t")  # the old token's late DELETE changes nothing
    assert p.delete("3", "k/3/cc-t") and "3" not in p


def test_a_silent_member_whose_token_then_goes_is_not_reported_gone_twice():
    p = Presence(lease=1.0)
    p.put("4", "k", "n", now=0.0)
    assert p.expire(now=2.0) == ["4"]
    assert not p.delete("4", "k")


def test_beats_are_messages_with_owned_keys():
    b = Beat(sender="2", token="0a1b2c3d", seq=12)
    assert decode(encode(b), Beat) == b
    with pytest.raises(DecodeError):
        decode(encode(Beat(sender="2", token="x", seq=-1)), Beat)
    assert owner_of(keys.beat("t", "agent", 2)) == "agent-2"
    assert owner_of(keys.beat("t", "coordinator")) == "coordinator"
    assert keys.parse_robot(keys.beat("t", "agent", 2)) == 2
    assert token_nonce("0a1b2c3d-ff-ee") == "0a1b2c3d" and token_nonce(None) == ""


def test_a_copy_undeclared_and_declared_again_gets_no_grace_and_no_replay():
    p = Presence(lease=5.0)
    p.put("2", "k/2/aa-t", "aa", now=0.0)
    assert p.beat("2", "aa", 7, now=1.0) == "ok"
    assert p.expire(now=6.5) == ["2"]  # the member died; a copy keeps its key alive
    assert not p.delete("2", "k/2/aa-t")  # the copy goes: nobody was present anyway
    assert not p.put("2", "k/2/aa-t", "aa", now=7.0)  # ...and comes back: not present
    assert "2" not in p
    assert p.beat("2", "aa", 7, now=7.1) == "beat_replayed"  # its recorded beats
    assert "2" not in p
    # a restarted member declares a new token: a new nonce, its own lease of grace
    assert p.put("2", "k/2/bb-t", "bb", now=8.0) and "2" in p


def test_without_keys_a_beat_s_own_nonce_names_the_process():
    p = Presence(lease=5.0, bound=False)
    p.put("c", "k/c", "", now=0.0)  # no proof, no nonce
    assert p.beat("", "", 0, now=0.1) == "early"
    assert p.beat("c", "p1", 0, now=0.1) == "ok" and p.beat("c", "p1", 50, now=0.2) == "ok"
    assert p.beat("c", "p1", 3, now=0.3) == "beat_replayed"
    assert p.beat("c", "p2", 0, now=0.4) == "ok"  # a restarted process counts from 0
