"""The stage input: everything a planner replica needs, as one immutable value.

Its canonical byte encoding is a msgpack array of integers and strings in a fixed
field order (no maps, no floats), so its sha256 digest is the same on every machine.
Replicas publish that digest and the digest of their joint solution; equal digests
prove they solved the same problem and chose the same answer.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import msgpack

from shared.core.quant import qpos, qprob, unqpos
from shared.core.world import Point, World

__all__ = ["Member", "Body", "StageInput", "world_digest", "solution_digest", "SCHEMA"]

SCHEMA = 1


@dataclass(frozen=True, slots=True)
class Member:
    """One robot taking part in a stage: its vertex id and position in micrometres."""

    robot: int
    vertex: str
    x_um: int
    y_um: int
    # beyond the paper: the vertex it has just come from when nothing else changed since
    # the stage before (no visit, belief or membership change); the planners do not send
    # it straight back there (docs/protocol.md, "Commitment")
    came_from: str = ""
    # beyond the paper, on the same stages: the goal sectors, in order, of the route the
    # `route` planner gave the member at the stage before, as its agent reported it; the
    # planner keeps the team's routes when they still cover the goal (docs/protocol.md)
    route: tuple[str, ...] = ()
    # beyond the paper, `route` only: the operator the member is in the middle of (it did
    # not finish at the event that formed this stage), "<op> <target vertex id>"; the
    # `route` planner lets it finish before anything else (docs/protocol.md, "Commitment")
    doing: str = ""

    @property
    def position(self) -> Point:
        return Point(unqpos(self.x_um), unqpos(self.y_um))

    @classmethod
    def at(cls, robot: int, vertex: str, p: Point, came_from: str = "") -> "Member":
        return cls(robot, vertex, qpos(p[0]), qpos(p[1]), came_from)

    def astuple(self) -> list:
        """[robot, vertex, x, y] and then, each only when it or one after it is set,
        came_from, route, doing (so a member without them encodes as before)."""
        t = [self.robot, self.vertex, self.x_um, self.y_um]
        if self.doing:
            return t + [self.came_from, list(self.route), self.doing]
        if self.route:
            return t + [self.came_from, list(self.route)]
        return t + [self.came_from] if self.came_from else t


@dataclass(frozen=True, slots=True)
class Body:
    """A robot that left the team, still standing in the world at its last pose."""

    robot: int
    x_um: int
    y_um: int

    @property
    def position(self) -> Point:
        return Point(unqpos(self.x_um), unqpos(self.y_um))


@dataclass(frozen=True, slots=True)
class StageInput:
    """Stage `stage` of epoch `epoch`: members (sorted by id), visited set, goal, beliefs."""

    team: str
    epoch: int
    stage: int
    world: str  # world_digest of the world the members plan in
    members: tuple[Member, ...]
    visited: tuple[str, ...]
    goal: tuple[str, ...]
    beliefs: tuple[tuple[str, int], ...]  # (door id, open probability in ppm), door order
    game: str = "team"
    energy: str = "physical"
    planner: str = "game"
    # beyond the paper (docs/protocol.md, "Contention and failures"): robots that left the
    # team, at their last pose, and the edges on which actions timed out, with the count
    bodies: tuple[Body, ...] = ()
    blocked: tuple[tuple[str, str, int], ...] = ()  # (from vertex, to vertex, failures), sorted
    # [canonical bytes, their digest], filled on first use: the coordinator logs, digests
    # and sends each stage, an agent digests it in its plan and its status
    _memo: list = field(default_factory=list, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        ids = [m.robot for m in self.members]
        if ids != sorted(set(ids)):
            raise ValueError("members must be sorted by robot id without duplicates")
        bids = [b.robot for b in self.bodies]
        if bids != sorted(set(bids)) or set(bids) & set(ids):
            raise ValueError("bodies must be sorted by robot id, none of them a member")
        if list(self.blocked) != sorted(set(self.blocked)) or any(c < 1 for *_, c in self.blocked):
            raise ValueError("blocked edges must be sorted, unique, with failures >= 1")

    def astuple(self) -> list:
        t = [SCHEMA, self.team, self.epoch, self.stage, self.world,
                [m.astuple() for m in self.members],
                list(self.visited), list(self.goal), [list(b) for b in self.beliefs],
                self.game, self.energy, self.planner]
        if self.bodies or self.blocked:  # omitted when empty: such stages encode as before
            t += [[[b.robot, b.x_um, b.y_um] for b in self.bodies],
                  [list(e) for e in self.blocked]]
        return t

    def encode(self) -> bytes:
        """Canonical bytes (msgpack array, fixed field order), encoded once."""
        if not self._memo:  # slice stores: two threads racing here still leave one entry
            self._memo[0:1] = [msgpack.packb(self.astuple(), use_bin_type=True)]
        return self._memo[0]

    @classmethod
    def decode(cls, data: bytes) -> "StageInput":
        """Inverse of `encode`; raises ValueError on anything malformed."""
        try:
            t = msgpack.unpackb(data, raw=False, strict_map_key=True)
        except Exception as e:  # msgpack raises several unrelated types
            raise ValueError(f"not msgpack: {e}") from None
        return cls.from_tuple(t)

    @classmethod
    def from_tuple(cls, t) -> "StageInput":
        if not isinstance(t, list) or len(t) not in (12, 14) or not _is_int(t[0]) or t[0] != SCHEMA:
            raise ValueError("not a stage input of schema %d" % SCHEMA)
        _, team, epoch, stage, world, members, visited, goal, beliefs, game, energy, planner = t[:12]
        bodies, blocked = t[12:] if len(t) == 14 else ([], [])
        _check(isinstance(team, str) and isinstance(world, str), "team/world")
        _check(_is_int(epoch) and _is_int(stage) and epoch >= 0 and stage >= 0, "epoch/stage")
        _check(isinstance(members, list) and all(_member_ok(m) for m in members), "members")
        _check(isinstance(visited, list) and all(isinstance(v, str) for v in visited), "visited")
        _check(isinstance(goal, list) and all(isinstance(v, str) for v in goal), "goal")
        _check(isinstance(beliefs, list) and all(
            isinstance(b, list) and len(b) == 2 and isinstance(b[0], str) and _is_int(b[1])
            and 0 <= b[1] <= 1_000_000 for b in beliefs), "beliefs")
        _check(all(isinstance(x, str) for x in (game, energy, planner)), "game/energy/planner")
        _check(isinstance(bodies, list) and all(
            isinstance(b, list) and len(b) == 3 and all(_is_int(x) for x in b) for b in bodies),
            "bodies")
        _check(isinstance(blocked, list) and all(
            isinstance(e, list) and len(e) == 3 and isinstance(e[0], str)
            and isinstance(e[1], str) and _is_int(e[2]) for e in blocked), "blocked")
        _check(len(t) == 12 or bool(bodies or blocked), "bodies/blocked (empty ones are omitted)")
        return cls(team, epoch, stage, world,
                   tuple(Member(*m[:5], *((tuple(m[5]),) if len(m) >= 6 else ()), *m[6:])
                         for m in members),
                   tuple(visited), tuple(goal), tuple((b[0], b[1]) for b in beliefs),
                   game, energy, planner, tuple(Body(*b) for b in bodies),
                   tuple((e[0], e[1], e[2]) for e in blocked))

    def digest(self) -> str:
        """sha256 hex of the canonical encoding."""
        if len(self._memo) < 2:
            self._memo[1:2] = [hashlib.sha256(self.encode()).hexdigest()]
        return self._memo[1]

    @classmethod
    def initial(cls, world: World, team: str = "default", robots=None, **kw) -> "StageInput":
        """Stage 1 of a world: its robots at their starts, M_V = their start sectors."""
        starts = [r for r in world.robots if robots is None or r.id in robots]
        members = tuple(Member.at(r.id, r.sector, r.position) for r in starts)
        order = [s.id for s in world.sectors]
        visited = tuple(sorted({r.sector for r in starts} & set(world.goal), key=order.index))
        return cls(team=team, epoch=kw.pop("epoch", 0), stage=kw.pop("stage", 1),
                   world=world_digest(world), members=members, visited=visited,
                   goal=tuple(world.goal), beliefs=default_beliefs(world), **kw)


def default_beliefs(world: World) -> tuple[tuple[str, int], ...]:
    return tuple((d.id, qprob(d.open_probability)) for d in world.doors)


def world_digest(world: World) -> str:
    """sha256 hex of a world's planning content (geometry, graph, parameters)."""
    p = world.params
    t = [SCHEMA,
         [[s.id, qpos(s.xmin), qpos(s.ymin), qpos(s.xmax), qpos(s.ymax), qprob(s.clutter)]
          for s in world.sectors],
         [[d.id, qpos(d.cx), qpos(d.cy), qpos(d.radius), qprob(d.open_probability), list(d.sectors)]
          for d in world.doors],
         [list(ln) for ln in world.links], list(world.goal),
         [qprob(p.a), qprob(p.reward), qpos(p.robot_diameter), qpos(p.portal_clearance)]]
    return hashlib.sha256(msgpack.packb(t, use_bin_type=True)).hexdigest()


def solution_digest(stage_digest: str, robots: tuple[int, ...], labels: tuple[str, ...]) -> str:
    """sha256 hex binding a joint action (robot ids and action labels) to its stage input."""
    data = msgpack.packb([stage_digest, list(robots), list(labels)], use_bin_type=True)
    return hashlib.sha256(data).hexdigest()


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _member_ok(m) -> bool:
    """A member's list in its one canonical form (Member.astuple)."""
    if not (isinstance(m, list) and 4 <= len(m) <= 7 and _is_int(m[0]) and isinstance(m[1], str)
            and _is_int(m[2]) and _is_int(m[3])):
        return False
    if len(m) >= 5 and not (isinstance(m[4], str) and (m[4] or len(m) > 5)):
        return False
    if len(m) >= 6 and not (isinstance(m[5], list) and all(isinstance(v, str) for v in m[5])
                            and (m[5] or len(m) > 6)):
        return False
    return len(m) < 7 or (isinstance(m[6], str) and bool(m[6]))


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"malformed stage input field {what}")
