"""Every message on the wire: one frozen dataclass each, msgpack-encoded, validated on decode.

Each message is a msgpack map with `v` (schema version), `kind` and `sender`, plus its
own fields; `stage`/`epoch` where it has one. `decode(data, Kind)` returns the message
or raises `DecodeError` for anything malformed (wrong bytes, schema, kind, types or
ranges); receivers drop such samples and count them (`DropCounter`).
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, ClassVar, TypeVar, get_type_hints

import msgpack

__all__ = [
    "SCHEMA", "DecodeError", "Message", "Pose", "Scan", "Cmd", "DoorState", "Control",
    "Stage", "End", "Status", "Event", "Clock", "Ack", "Beat", "Held", "encode", "decode", "DropCounter",
]

SCHEMA = 1
_MAX_BYTES = 1 << 20


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected kind."""


@dataclass(frozen=True, slots=True)
class Message:
    KIND: ClassVar[str] = ""
    sender: str

    def validate(self) -> None:
        """Range checks beyond types; raise DecodeError."""


T = TypeVar("T", bound=Message)


@dataclass(frozen=True, slots=True)
class Pose(Message):
    """worldsim -> all: a robot's pose and vertex at simulated time t."""

    KIND: ClassVar[str] = "pose"
    robot: int
    t: float
    tick: int
    x: float
    y: float
    theta: float
    vertex: str
    vel: float = 0.0
    omega: float = 0.0

    def validate(self) -> None:
        _positive_id(self.robot)
        _nonneg(self.tick, "tick")


@dataclass(frozen=True, slots=True)
class Scan(Message):
    """worldsim -> agent: 8 ranges (m, counter-clockwise from the heading) at tick."""

    KIND: ClassVar[str] = "scan"
    robot: int
    t: float
    tick: int
    ranges: tuple[float, ...]
    x: float
    y: float
    theta: float
    vertex: str
    epoch: int = 0  # the newest (epoch, stage) of the cmds that produced this tick
    stage: int = 0
    ended: str = ""  # the run's end status once worldsim has seen the End ("" while running)

    def validate(self) -> None:
        _positive_id(self.robot)
        _nonneg(self.tick, "tick")
        if len(self.ranges) != 8 or any(r < 0 for r in self.ranges):
            raise DecodeError("ranges must be 8 non-negative numbers")


@dataclass(frozen=True, slots=True)
class Cmd(Message):
    """agent -> worldsim: velocity set-point (vel m/s, omega rad/s) answering the scan of `tick`."""

    KIND: ClassVar[str] = "cmd"
    robot: int
    tick: int
    vel: float
    omega: float
    epoch: int = 0  # the stage the agent acted under
    stage: int = 0
    # no answer yet: the agent reported an event at this tick and answers once the next
    # stage exists (lockstep); worldsim tells the coordinator who holds a tick (`Held`)
    hold: bool = False

    def validate(self) -> None:
        _positive_id(self.robot)
        _nonneg(self.tick, "tick")
        if self.sender != str(self.robot):
            raise DecodeError("a cmd must be sent by its robot")


@dataclass(frozen=True, slots=True)
class Held(Message):
    """worldsim -> coordinator (lockstep): every live agent has answered tick `tick` but
    `robots`, which hold it (each reported an event of that tick): the events of a tick
    are all known, so the stage they form does not depend on which arrives first."""

    KIND: ClassVar[str] = "held"
    tick: int
    robots: tuple[int, ...]

    def validate(self) -> None:
        _nonneg(self.tick, "tick")
        if list(self.robots) != sorted(set(self.robots)) or not self.robots:
            raise DecodeError("held robots must be distinct, sorted and at least one")
        for r in self.robots:
            _positive_id(r)


@dataclass(frozen=True, slots=True)
class Clock(Message):
    """worldsim --ros2 -> an agent on a ROS 2 body: what a team Scan carries besides the
    sensors (the stage the commands announced, the run's end) from tick `tick` on, and
    the tick rate that turns the ROS stamps into ticks; sent when it changes, before the
    robot's LaserScan and Odometry of that tick (docs/ros2.md, "Pacing")."""

    KIND: ClassVar[str] = "clock"
    tick: int
    t: float
    epoch: int = 0
    stage: int = 0
    ended: str = ""
    hz: int = 20

    def validate(self) -> None:
        _nonneg(self.tick, "tick")
        if self.hz <= 0:
            raise DecodeError("hz must be positive")


@dataclass(frozen=True, slots=True)
class Ack(Message):
    """agent on a ROS 2 body -> worldsim --ros2, right before its cmd_vel Twist numbered
    `seq` answering the scan of `tick`, when it acts under a newer (epoch, stage) than the
    world announced: the stage that Twist announces."""

    KIND: ClassVar[str] = "ack"
    robot: int
    tick: int
    seq: int
    epoch: int = 0
    stage: int = 0

    def validate(self) -> None:
        _positive_id(self.robot)
        _nonneg(self.tick, "tick")
        _nonneg(self.seq, "seq")
        if self.sender != str(self.robot):
            raise DecodeError("an ack must be sent by its robot")


@dataclass(frozen=True, slots=True)
class DoorState(Message):
    """worldsim -> all: a door's true state."""

    KIND: ClassVar[str] = "door"
    door: str
    open: bool
    t: float


@dataclass(frozen=True, slots=True)
class Control(Message):
    """operator -> worldsim: `door` (door, open), `pause`, `resume`."""

    KIND: ClassVar[str] = "control"
    verb: str
    door: str = ""
    open: bool = True

    def validate(self) -> None:
        if self.verb not in ("door", "pause", "resume"):
            raise DecodeError(f"unknown control verb {self.verb!r}")


@dataclass(frozen=True, slots=True)
class Stage(Message):
    """coordinator -> all: stage input of (epoch, stage), whole (shared.core.stage encoding)."""

    KIND: ClassVar[str] = "stage"
    epoch: int
    stage: int
    reason: str
    input: bytes
    tick: int = 0

    def validate(self) -> None:
        _nonneg(self.epoch, "epoch")
        _nonneg(self.stage, "stage")


@dataclass(frozen=True, slots=True)
class End(Message):
    """coordinator -> all: the run is over."""

    KIND: ClassVar[str] = "end"
    epoch: int
    stage: int
    status: str
    visited: tuple[str, ...]
    unreachable: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Status(Message):
    """agent -> all: what a replica solved and what its robot does."""

    KIND: ClassVar[str] = "status"
    robot: int
    epoch: int
    stage: int
    vertex: str
    action: str
    input_digest: str
    solution_digest: str
    visited: tuple[str, ...]
    mode: str = "run"
    distance: float = 0.0
    energy: float = 0.0
    plan_ms: float = 0.0
    # `route`: the goal sectors of its own route in that stage's plan, in order; the
    # coordinator carries them into the next stage when it brings nothing new
    route: tuple[str, ...] = ()
    doing: str = ""  # its action for that stage, "<op> <target vertex id>" ("" for Wait)

    def validate(self) -> None:
        _positive_id(self.robot)
        if self.sender != str(self.robot):
            raise DecodeError("a status must be sent by its robot")
        if len(self.route) > 4096:
            raise DecodeError("a route of more than 4096 sectors")


@dataclass(frozen=True, slots=True)
class Event(Message):
    """agent -> coordinator: `done`, `failed` or `vertex` (moved otherwise) during a stage."""

    KIND: ClassVar[str] = "event"
    robot: int
    epoch: int
    stage: int
    event: str
    vertex: str
    x_um: int
    y_um: int
    reason: str = ""
    door: str = ""
    tick: int = -1  # the scan tick it was sensed at (-1: unknown)
    target: str = ""  # the target vertex of the action the event is about

    def validate(self) -> None:
        _positive_id(self.robot)
        if self.sender != str(self.robot):
            raise DecodeError("an event must be sent by its robot")
        if self.tick < -1:
            raise DecodeError("tick must be >= -1")
        if self.event not in ("done", "failed", "vertex"):
            raise DecodeError(f"unknown event {self.event!r}")


@dataclass(frozen=True, slots=True)
class Beat(Message):
    """member -> its watchers: still here. `token` is the nonce of the sender's liveliness
    token (shared.wire.auth.Presence), `seq` counts up from 0 for that token."""

    KIND: ClassVar[str] = "beat"
    token: str
    seq: int

    def validate(self) -> None:
        _nonneg(self.seq, "seq")
        if len(self.token) > 64:
            raise DecodeError("token nonce longer than 64 characters")


def encode(msg: Message) -> bytes:
    d = {"v": SCHEMA, "kind": msg.KIND}
    for name in _spec(type(msg)).names:
        val = getattr(msg, name)
        d[name] = list(val) if isinstance(val, tuple) else val
    return msgpack.packb(d, use_bin_type=True)


def decode(data: bytes, kind: type[T]) -> T:
    """The message of type `kind` in data; DecodeError if it is anything else."""
    if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) > _MAX_BYTES:
        raise DecodeError("payload is not bytes or too large")
    try:
        d = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises many types for garbage
        raise DecodeError(f"not msgpack ({type(e).__name__})") from None
    if not isinstance(d, dict):
        raise DecodeError("not a map")
    if d.get("v") != SCHEMA:
        raise DecodeError(f"schema version {d.get('v')!r}, expected {SCHEMA}")
    if d.get("kind") != kind.KIND:
        raise DecodeError(f"kind {d.get('kind')!r}, expected {kind.KIND!r}")
    spec = _spec(kind)
    args = {}
    for name, coerce, required in spec.fields:
        if name in d:
            args[name] = coerce(d[name], name)
        elif required:
            raise DecodeError(f"missing field {name!r}")
    if len(d) > len(args) + 2:
        extra = set(d) - spec.allowed
        if extra:  # str() first: msgpack map keys may be bytes too (no order with str)
            raise DecodeError(f"unknown fields {sorted(map(str, extra))}")
    msg = kind(**args)
    msg.validate()
    return msg


@dataclass(frozen=True, slots=True)
class _Spec:
    """A message kind's fields in order, each (name, coerce(value, name), required)."""

    names: tuple[str, ...]
    fields: tuple[tuple[str, Any, bool], ...]
    allowed: frozenset[str]


_SPECS: dict[type, _Spec] = {}


def _spec(kind: type) -> _Spec:
    spec = _SPECS.get(kind)
    if spec is None:
        hints = get_type_hints(kind)
        fs = fields(kind)
        spec = _SPECS[kind] = _Spec(
            tuple(f.name for f in fs),
            tuple((f.name, _coercer(hints[f.name]), f.default is MISSING) for f in fs),
            frozenset(f.name for f in fs) | {"v", "kind"})
    return spec


def _wrong(name: str) -> DecodeError:
    return DecodeError(f"field {name!r} has the wrong type")


def _int(x: Any, name: str) -> int:
    if type(x) is int and -(2**62) < x < 2**62:  # type(): a bool is no int here
        return x
    raise _wrong(name)


def _float(x: Any, name: str) -> float:
    if (type(x) is float or type(x) is int) and math.isfinite(x):
        return float(x)
    raise _wrong(name)


def _str(x: Any, name: str) -> str:
    if isinstance(x, str) and len(x) <= 4096:
        return x
    raise _wrong(name)


def _bool(x: Any, name: str) -> bool:
    if isinstance(x, bool):
        return x
    raise _wrong(name)


def _bytes(x: Any, name: str) -> bytes:
    if isinstance(x, bytes):
        return x
    raise _wrong(name)


def _coercer(t: Any):
    """The checking conversion of a wire value to field type t (DecodeError if it is not one)."""
    simple = {bool: _bool, int: _int, float: _float, str: _str, bytes: _bytes}
    if t in simple:
        return simple[t]
    if getattr(t, "__origin__", None) is tuple:
        inner = _coercer(t.__args__[0])

        def seq(x: Any, name: str) -> tuple:
            if isinstance(x, list) and len(x) <= 100_000:
                return tuple([inner(e, name) for e in x])
            raise _wrong(name)
        return seq
    raise TypeError(f"no wire coercion for field type {t!r}")


def _positive_id(r: int) -> None:
    if not 1 <= r <= 1_000_000:
        raise DecodeError(f"robot id {r} out of range")


def _nonneg(x: int, what: str) -> None:
    if x < 0:
        raise DecodeError(f"{what} is negative")


class DropCounter:
    """Counts dropped samples by key kind and reason (thread-safe); shown by `inspect`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def drop(self, what: str) -> None:
        with self._lock:
            self._counts[what] += 1

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


def as_dict(msg: Message) -> dict:
    return asdict(msg)
