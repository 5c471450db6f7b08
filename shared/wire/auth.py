"""Message authentication of a team, in every mode (peer mode included).

Every sample a team member publishes carries, in its Zenoh *attachment* (payload schemas
are unchanged), who sent it and one HMAC-SHA256 tag (truncated to 128 bits) per role
meant to read it. The tag of a sample from role S to role R is keyed by K(S -> R),
derived from the run's team secret:

    K(S -> R) = HMAC-SHA256(secret, "nashteam/<PROTOCOL>/<team>/<run id>/<S>><R>")

and covers the key expression and the payload. A process holds only the keys of its own
role (`role.key`: K(me -> x) and K(x -> me) for every other role x, never the secret),
so agent 1 can tag nothing as the coordinator, worldsim or agent 2: only its own
samples, and only for their true readers. The run id (fresh for every `nashteam run`,
and for every `nashteam keys`) is in every key: a recording of one run, replayed into
another run of the same team, is tagged with keys nobody holds any more.

Roles: `coordinator`, `worldsim`, `agent-<id>`, `operator` (world/control), `observer`
(the launcher's and tools' reading sessions). Liveliness tokens carry no payload: a
token's key gets a last chunk `<nonce>-<tag>-<tag>` whose tags (64 bits each, over the
token's key and the nonce) its readers check, so a forged token cannot make a member.

A process without a key file (`Keyring.none()`) tags nothing and accepts everything,
as before this module; `nashteam run` always makes keys, so its default is protected.
"""

from __future__ import annotations

import hmac
import json
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import msgpack

__all__ = ["PROTOCOL", "Keyring", "TeamKeys", "KeyFileError", "roles_for", "agent_role",
           "write_key_files", "FIXED_ROLES", "keyring_for", "take_warnings", "Tokens", "Presence", "token_nonce", "owner_of"]

PROTOCOL = 2  # the authentication protocol; in every key, and in every key file (2: beats)
FIXED_ROLES = ("coordinator", "worldsim", "operator", "observer")
_TAG = 16  # bytes of a sample's tag
_TOKEN_TAG = 8  # bytes of a liveliness token's tag
_NONCE = 4  # bytes of a token's nonce


class KeyFileError(ValueError):
    """A key file that is missing, malformed, of another protocol or another team."""


def agent_role(robot: int | str) -> str:
    return f"agent-{robot}"


def roles_for(robots: Iterable[int]) -> list[str]:
    """Every role of a team whose world has these robot ids."""
    return list(FIXED_ROLES) + [agent_role(r) for r in robots]


def _derive(secret: bytes, team: str, run: str, sender: str, receiver: str) -> bytes:
    label = f"nashteam/{PROTOCOL}/{team}/{run}/{sender}>{receiver}".encode()
    return hmac.digest(secret, label, "sha256")


def _mac(key: bytes, keyexpr: str, payload: bytes, n: int = _TAG) -> bytes:
    return hmac.digest(key, keyexpr.encode() + b"\0" + payload, "sha256")[:n]


@dataclass(frozen=True)
class TeamKeys:
    """The secret of one run of one team: every role's keyring can be derived from it
    (held only by whoever makes the key files: `nashteam run`, `nashteam keys`)."""

    team: str
    run: str
    secret: bytes
    roles: tuple[str, ...]

    @classmethod
    def fresh(cls, team: str, robots: Iterable[int]) -> "TeamKeys":
        return cls(team, secrets.token_hex(8), secrets.token_bytes(32), tuple(roles_for(robots)))

    def keyring(self, role: str) -> "Keyring":
        if role not in self.roles:
            raise KeyError(role)
        others = [r for r in self.roles if r != role]
        return Keyring(role, self.team, self.run,
                       tx={r: _derive(self.secret, self.team, self.run, role, r) for r in others},
                       rx={r: _derive(self.secret, self.team, self.run, r, role) for r in others})


@dataclass(frozen=True)
class Keyring:
    """One role's keys: tags what it sends, checks what it receives."""

    role: str = ""
    team: str = ""
    run: str = ""
    tx: dict[str, bytes] = field(default_factory=dict)  # receiver -> K(role -> receiver)
    rx: dict[str, bytes] = field(default_factory=dict)  # sender -> K(sender -> role)

    @classmethod
    def none(cls) -> "Keyring":
        """No keys: tag nothing, accept everything (a process started without a key file)."""
        return cls()

    @property
    def enabled(self) -> bool:
        return bool(self.role)

    # ---- samples ------------------------------------------------------------------

    def tag(self, keyexpr: str, payload: bytes, to: Iterable[str]) -> bytes | None:
        """The attachment for a sample on `keyexpr` read by the roles `to` (None: no keys)."""
        if not self.role:
            return None
        macs = {r: _mac(self.tx[r], keyexpr, payload) for r in to if r in self.tx}
        return msgpack.packb([PROTOCOL, self.role, macs], use_bin_type=True)

    def check(self, sample, sender: str | None) -> bool:
        """Whether `sample` was sent by role `sender` (any role if None) of this run and
        tagged for us. Without keys, always True."""
        if not self.role:
            return True
        att = sample.attachment
        if att is None:
            return False
        return self.check_raw(str(sample.key_expr), sample.payload.to_bytes(), att.to_bytes(),
                              sender) is not None

    def check_raw(self, keyexpr: str, payload: bytes, attachment: bytes,
                  sender: str | None) -> str | None:
        """The sending role if the attachment authenticates the payload, else None."""
        try:
            version, who, macs = msgpack.unpackb(attachment, raw=False)
            mac = macs[self.role]
        except Exception:  # not ours, truncated, garbage: all the same
            return None
        if version != PROTOCOL or not isinstance(who, str) or not isinstance(mac, bytes):
            return None
        if sender is not None and who != sender:
            return None
        key = self.rx.get(who)
        if key is None or not hmac.compare_digest(mac, _mac(key, keyexpr, payload)):
            return None
        return who

    # ---- liveliness tokens ----------------------------------------------------------

    def token_proof(self, keyexpr: str, to: Iterable[str]) -> str | None:
        """The proof chunk of our token on `keyexpr` for its readers `to` (None: no keys)."""
        if not self.role:
            return None
        nonce = secrets.token_hex(_NONCE)
        tags = [_mac(self.tx[r], keyexpr, nonce.encode(), _TOKEN_TAG).hex()
                for r in sorted(to) if r in self.tx]
        return "-".join([nonce, *tags])

    def check_token(self, keyexpr: str, proof: str | None, sender: str) -> bool:
        """Whether a token on `keyexpr` with last chunk `proof` is `sender`'s (True without keys)."""
        if not self.role:
            return True
        key = self.rx.get(sender)
        if key is None or not proof or "-" not in proof:
            return False
        nonce, *tags = proof.split("-")
        want = _mac(key, keyexpr, nonce.encode(), _TOKEN_TAG).hex()
        return any(hmac.compare_digest(t, want) for t in tags)

    # ---- files ----------------------------------------------------------------------

    def to_json(self) -> str:
        return json.dumps({"nashteam_keys": PROTOCOL, "team": self.team, "run": self.run,
                           "role": self.role, "tx": {r: k.hex() for r, k in self.tx.items()},
                           "rx": {r: k.hex() for r, k in self.rx.items()}}, indent=1)

    @classmethod
    def load(cls, path: str | Path, team: str | None = None, role: str | None = None) -> "Keyring":
        """A role's key file; KeyFileError naming what is wrong (one line)."""
        try:
            d = json.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as e:
            raise KeyFileError(f"key file {path}: {e.strerror or e}") from None
        except ValueError:
            raise KeyFileError(f"key file {path}: not JSON") from None
        if not isinstance(d, dict) or "nashteam_keys" not in d:
            raise KeyFileError(f"key file {path}: not a nashteam key file")
        if d["nashteam_keys"] != PROTOCOL:
            raise KeyFileError(f"key file {path}: protocol {d['nashteam_keys']!r}, this nashteam "
                               f"speaks protocol {PROTOCOL}: make the team's keys again")
        try:
            ring = cls(str(d["role"]), str(d["team"]), str(d["run"]),
                       tx={r: bytes.fromhex(k) for r, k in d["tx"].items()},
                       rx={r: bytes.fromhex(k) for r, k in d["rx"].items()})
        except (KeyError, AttributeError, TypeError, ValueError):
            raise KeyFileError(f"key file {path}: malformed") from None
        if team is not None and ring.team != team:
            raise KeyFileError(f"key file {path}: for team {ring.team!r}, not {team!r}")
        if role is not None and ring.role != role:
            raise KeyFileError(f"key file {path}: for role {ring.role!r}, not {role!r}")
        return ring


def write_key_files(keys: TeamKeys, out: Path, roles: Iterable[str] | None = None) -> list[Path]:
    """One `<role>.key` file (mode 0600) per role in `out`; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for role in roles or keys.roles:
        p = out / f"{role}.key"
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(keys.keyring(role).to_json() + "\n")
        written.append(p)
    return written


_PENDING: list[str] = []  # warnings said once the process is up (a bad command line: one line)


def take_warnings() -> list[str]:
    """The warnings `keyring_for` kept back, once (shared.wire.runtime.announce_ready)."""
    out = list(_PENDING)
    _PENDING.clear()
    return out


def keyring_for(key_file: str | None, team: str, role: str, warn=None) -> Keyring:
    """The keyring a process of `role` runs with: from its key file, or none without one
    (a warning on stderr when the process is ready, or through `warn`). UsageError for a
    bad file."""
    from shared.errors import UsageError

    if key_file is None:
        (warn or _PENDING.append)(
            f"warning: no --key-file: {role} neither authenticates what it sends nor checks "
            f"what it receives")
        return Keyring.none()
    try:
        return Keyring.load(key_file, team=team, role=role)
    except KeyFileError as e:
        raise UsageError(str(e)) from None


class Tokens:
    """The liveliness tokens of one kind of role, one current key per id: a restarted
    process's new token (new proof) replaces the old, whose late DELETE then changes
    nothing."""

    def __init__(self) -> None:
        self._cur: dict[str, str] = {}

    def put(self, ident: str, key: str) -> bool:
        """A token appeared; True if the id was not live."""
        new = ident not in self._cur
        self._cur[ident] = key
        return new

    def __contains__(self, ident: str) -> bool:
        return ident in self._cur

    def delete(self, ident: str, key: str) -> bool:
        """A token vanished; True if it was the id's current one (the id is gone)."""
        if self._cur.get(ident) != key:
            return False
        del self._cur[ident]
        return True


def token_nonce(proof: str | None) -> str:
    """The nonce of a token proof (`Keyring.token_proof`); "" without one (no keys)."""
    return proof.split("-", 1)[0] if proof else ""


class Presence:
    """Who of one kind of role is here: a member counts while its current liveliness token
    lives *and* it beats (`shared.wire.messages.Beat`, every `runtime.BEAT_S`).

    Tokens alone cannot tell: an outsider who declares a copy of a live member's token key
    keeps that key alive after the member dies (Zenoh aggregates tokens on one key, so the
    member's own undeclare shows no DELETE). Beats are tagged with the run's keys, bound to
    the nonce of the member's current token and counted up, so a copy can neither make nor
    replay them: a member silent for `lease` seconds is gone until it beats again. A new
    token starts a lease of grace (its first beat may be on the way); a token whose nonce
    was seen before (the copy undeclared and declared again) keeps its last seq and gets no
    grace. `bound` False (no keys: tokens carry no nonce): a beat's own nonce names the
    process, a new one starts a new incarnation (nothing is protected without keys)."""

    _RETIRED = 64  # nonces remembered per id after their token went

    def __init__(self, lease: float, bound: bool = True):
        self.lease = lease
        self.bound = bound
        self._tokens = Tokens()
        self._beat: dict[str, tuple[str, int, float]] = {}  # id -> (nonce, seq, time)
        self._retired: dict[str, dict[str, tuple[int, float]]] = {}  # id -> nonce -> seq, time
        self._silent: set[str] = set()

    def __contains__(self, ident: str) -> bool:
        return ident in self._tokens and ident not in self._silent

    def put(self, ident: str, key: str, nonce: str, now: float) -> bool:
        """A token appeared; True if the id was not present and is now."""
        was = ident in self
        self._tokens.put(ident, key)
        old = self._retired.get(ident, {}).pop(nonce, None) if self.bound else None
        self._silent.discard(ident)
        if old is None:
            self._beat[ident] = (nonce, -1, now)
        else:  # a token we saw go: its beats must go on from where they were
            self._beat[ident] = (nonce, *old)
            if now - old[1] > self.lease:
                self._silent.add(ident)
        return not was and ident in self

    def delete(self, ident: str, key: str) -> bool:
        """A token vanished; True if the id was present and is gone now."""
        was = ident in self
        if not self._tokens.delete(ident, key):
            return False
        b = self._beat.pop(ident, None)
        if b is not None and self.bound:
            gone = self._retired.setdefault(ident, {})
            gone[b[0]] = (b[1], b[2])
            while len(gone) > self._RETIRED:
                gone.pop(next(iter(gone)))
        self._silent.discard(ident)
        return was

    def beat(self, ident: str, nonce: str, seq: int, now: float) -> str:
        """Take a beat: "ok", "back" (a silent member is present again), "early" (no token
        of the id seen yet: not counted, a beat can overtake its token), or the drop
        reason: "beat_other_token" (not the current token's), "beat_replayed"."""
        b = self._beat.get(ident)
        if b is None:
            return "early"
        if nonce != b[0]:
            if self.bound:
                return "beat_other_token"
            b = (nonce, -1, b[2])  # without keys: another process, counting anew
        if seq <= b[1]:
            return "beat_replayed"
        self._beat[ident] = (nonce, seq, now)
        if ident in self._silent:
            self._silent.discard(ident)
            return "back"
        return "ok"

    def expire(self, now: float) -> list[str]:
        """The members that have just gone silent (no beat for `lease` seconds), sorted."""
        out = sorted(i for i, (_, _, t) in self._beat.items()
                     if i not in self._silent and now - t > self.lease)
        self._silent.update(out)
        return out


def owner_of(keyexpr: str) -> str | None:
    """The role that may publish on `keyexpr` (nashteam/<team>/...), by the key tree."""
    parts = keyexpr.split("/")
    if len(parts) < 3:
        return None
    rest = parts[2:]
    if rest[0] in ("stage", "end", "state") or rest == ["beat", "coordinator"]:
        return "coordinator"
    if rest[0] == "agent" and len(rest) > 1:
        return agent_role(rest[1])
    if rest[:2] == ["world", "robot"] and len(rest) > 3:
        return agent_role(rest[2]) if rest[3] == "cmd" else "worldsim"
    if rest[:2] == ["world", "control"]:
        return "operator"
    if rest[0] == "world":
        return "worldsim"
    return None
