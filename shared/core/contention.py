"""What the paper leaves open: bodies in the way and actions that keep failing.

Pure functions of a world and a stage input, shared by the planner replicas and the
coordinator so that both see the same graph (docs/protocol.md, "Contention and
failures"). With no bodies and no failures they change nothing.
"""

from __future__ import annotations

import math
import weakref

from shared.core.actions import WAIT, Action
from shared.core.model import TRIES, Model
from shared.core.quant import q
from shared.core.stage import StageInput
from shared.core.world import World

__all__ = ["edge_failures", "blocking_doors", "share_doors", "exit_point", "standable",
           "EXIT_BEYOND", "WALL_CLEAR", "DISC_CLEAR"]

EXIT_BEYOND = 0.22  # m beyond the door's radius at which a TraverseDoor's drive ends
_EXIT_SLIDE = 9  # candidate exit points across the door's width
# then turned off the door's normal, 10 to 80 degrees either way: a sector too shallow
# for the straight exit (a narrow corridor) or a door facing it across the sector
_EXIT_TURNS = tuple((math.cos(a), math.sin(a)) for a in
                    (sign * math.radians(10 * k) for k in range(1, 9) for sign in (1, -1)))
WALL_CLEAR = 0.05  # m beyond the robot radius a planned path keeps from known walls
DISC_CLEAR = 0.08  # m beyond a door's radius a planned path keeps from its centre


def blocking_doors(world: World, stage: StageInput) -> tuple[str, ...]:
    """Doors with a body (a robot that left the team) inside their disc, in door order."""
    r = world.params.robot_diameter / 2.0
    out = []
    for d in world.doors:
        if any(math.hypot(b.position[0] - d.cx, b.position[1] - d.cy) < d.radius + r
               for b in stage.bodies):
            out.append(d.id)
    return tuple(out)


def exit_point(model: Model, dv: int, sv: int, bodies,
               toward: tuple[float, float] | None = None) -> tuple[float, float] | None:
    """Where a TraverseDoor from door vertex dv into sector sv ends: EXIT_BEYOND past the
    disc along the door's normal, slid across the door's width (nearest the centre line
    first), or where no slide stands, turned off the normal (`_EXIT_TURNS`): the first
    point where a robot stands in sv (`standable`) without touching a body; None when
    there is no such point (bodies block the exit, or the sector leaves no room).

    `toward` (a robot's own controller only, never a replica): where the straight exit is
    no place to stand, the exit nearest that point of all that are. A robot that drove
    into a door disc on its way along a narrow corridor leaves it on its way on, instead
    of where the first candidate lies, behind it, and into the disc again."""
    straight, points = _exits(model, dv, sv)
    rd = model.world.params.robot_diameter
    fits = [(i, p) for i, p in enumerate(points)
            if all(math.hypot(p[0] - b[0], p[1] - b[1]) >= rd for b in bodies)]
    if not fits:
        return None
    door = model.door_of(dv)
    if toward is None or straight or \
            math.hypot(toward[0] - door.cx, toward[1] - door.cy) <= door.radius:
        return fits[0][1]  # (a goal inside the disc, as a FindDoor's, says no way on)
    return min(fits, key=lambda f: (round(math.hypot(f[1][0] - toward[0],
                                                     f[1][1] - toward[1]), 9), f[0]))[1]


_EXITS: "weakref.WeakKeyDictionary[Model, dict]" = weakref.WeakKeyDictionary()


def _exits(model: Model, dv: int, sv: int) -> tuple[bool, tuple[tuple[float, float], ...]]:
    """Whether the straight exit stands, and the candidate exits that stand, in order:
    the slides across the door's width, or where none of them stands, the turned points
    (so where a straight exit stands, bodies close the exit as they did before there were
    turns). The world's geometry alone: computed once per model, door and sector."""
    memo = _EXITS.setdefault(model, {})
    got = memo.get((dv, sv))
    if got is None:
        door = model.door_of(dv)
        ex, ey = model.exit_point(dv, sv)
        nx, ny = (ex - door.cx) / door.radius, (ey - door.cy) / door.radius
        reach = door.radius + EXIT_BEYOND
        w = max(door.radius - model.world.params.robot_diameter / 2.0, 0.0)
        slides = sorted((w * (2 * k / (_EXIT_SLIDE - 1) - 1) for k in range(_EXIT_SLIDE)),
                        key=lambda o: (abs(o), o))
        points = [(door.cx + nx * reach - ny * o, door.cy + ny * reach + nx * o) for o in slides]
        points += [(door.cx + reach * (nx * c - ny * s), door.cy + reach * (ny * c + nx * s))
                   for c, s in _EXIT_TURNS]
        stand = [p for p in points[:_EXIT_SLIDE] if standable(model, sv, dv, *p)] or \
            [p for p in points[_EXIT_SLIDE:] if standable(model, sv, dv, *p)]
        got = memo[(dv, sv)] = (standable(model, sv, dv, *points[0]), tuple(stand))
    return got


def standable(model: Model, sv: int, dv: int, x: float, y: float) -> bool:
    """A robot centred at (x, y) stands in sector sv, as the controller's planned paths
    keep it: inside the sector, its body WALL_CLEAR from the sector's walls (a side
    open to a linked sector is no wall there) and its centre DISC_CLEAR beyond the disc
    of every door of the sector but dv (inside one, it would be in that door)."""
    s = model.sectors[sv]
    m = model.world.params.robot_diameter / 2.0 + WALL_CLEAR
    if not (s.xmin < x < s.xmax and s.ymin < y < s.ymax):
        return False
    for at, gap, axis, along in ((s.xmin, x - s.xmin, "v", y), (s.xmax, s.xmax - x, "v", y),
                                 (s.ymin, y - s.ymin, "h", x), (s.ymax, s.ymax - y, "h", x)):
        if gap < m and not any(w.axis == axis and abs(w.at - at) <= 1e-9
                               and w.lo + m <= along <= w.hi - m for w in model.portals[sv]):
            return False
    own = model.door_of(dv)
    return all(d is own or math.hypot(x - d.cx, y - d.cy) >= d.radius + DISC_CLEAR
               for d in model.doors_at[sv])


def edge_failures(world: World, stage: StageInput, model: Model | None = None
                  ) -> tuple[tuple[str, str, int], ...]:
    """The failure count of every edge the stage's graph must weigh or leave out, sorted.

    The stage's learned timeouts, plus, at TRIES (left out), the entries of a door a body
    stands in, from both sides (nobody may enter until the door is seen clear; a robot
    already inside may still leave), and both directions between a door and a sector
    where bodies leave no exit point (`exit_point`).
    """
    out = {(a, b): c for a, b, c in stage.blocked}

    def block(a: str, b: str) -> None:
        out[(a, b)] = max(out.get((a, b), 0), TRIES)

    for did in blocking_doors(world, stage):
        for sid in world.door(did).sectors:
            block(sid, did)
    if stage.bodies:
        m = model or Model(world)
        bodies = [b.position for b in stage.bodies]
        for j, d in enumerate(world.doors):
            for sid in d.sectors:
                if exit_point(m, m.n_sectors + j, m.index[sid], bodies) is None:
                    block(d.id, sid)
                    block(sid, d.id)
    return tuple(sorted((a, b, c) for (a, b), c in out.items()))


def share_doors(model: Model, stage: StageInput, verts, actions: tuple[Action, ...]
                ) -> tuple[Action, ...]:
    """One robot at a time through every door: the joint action with contention resolved.

    A door is contended when two or more members would use it in one stage: by FindDoor
    from its sectors, or inside its disc. Inside the disc beats outside, then the shorter
    straight drive to the door's centre, then the lower id; every other member that would
    enter the door waits this stage (and parks clear of it: a door disc holds one robot,
    and one that enters behind another sees it as a closed door), and one inside the disc
    head-on with the winner backs out the way the winner goes. A member that waits inside a door
    another member wants to enter is sent out to the side away from the first of them,
    so a door is never held by a robot at rest. Without contention the joint action is
    returned unchanged.
    """
    acts = list(actions)
    pos = [x.position for x in stage.members]
    wanted = _door_users(model, verts, acts)
    for j, door in enumerate(model.doors):
        dv = model.n_sectors + j
        if wanted is not None and len(wanted.get(dv, ())) < 2:
            continue  # fewer than two members use this door: nothing to share
        users = []  # (inside, drive, robot index, side it enters from or None)
        for i, (v, a) in enumerate(zip(verts, acts)):
            if v == dv:
                side = None if a.is_wait else _other_side(model, door, a.target)
                users.append((0, math.hypot(pos[i][0] - door.cx, pos[i][1] - door.cy), i, side))
            elif not a.is_wait and a.target == dv:
                users.append((1, math.hypot(pos[i][0] - door.cx, pos[i][1] - door.cy), i, v))
        if len(users) < 2:
            continue
        users.sort(key=lambda u: (u[0], q(u[1]), stage.members[u[2]].robot))
        first = users[0]
        if first[0] == 0 and first[3] is None:  # someone waits in the door: send it out
            comer = next((u for u in users if u[0] == 1), None)
            if comer is None:
                continue
            out = _other_side(model, door, comer[3])
            exit_ = next((a for a in model.actions(dv) if a.target == out), None)
            if exit_ is not None:
                acts[first[2]] = exit_
                first = (0, first[1], first[2], comer[3])
        for inside, _, i, side in users[1:]:
            if inside == 1:  # a door holds one robot: the others wait outside
                acts[i] = WAIT
                continue
            if side == first[3] or side is None:
                continue
            # inside too, head-on with the winner: back out the way the winner goes
            back = next((a for a in model.actions(dv)
                         if a.target == _other_side(model, door, first[3])), None)
            acts[i] = back if back is not None else WAIT
    return tuple(acts)


def _door_users(model: Model, verts, acts) -> dict[int, list[int]] | None:
    """door vertex -> the members that use it (inside it, or entering it), from the joint
    action as given; None when a member would use two doors (then an earlier door's
    changes could add a user to a later one, so every door is looked at). Otherwise
    share_doors changes a member only at its one door, so these lists stay right."""
    out: dict[int, list[int]] = {}
    for i, (v, a) in enumerate(zip(verts, acts)):
        doors = [v] if model.is_door(v) else []
        if not a.is_wait and model.is_door(a.target) and a.target != v:
            doors.append(a.target)
        if len(doors) > 1:
            return None
        for d in doors:
            out.setdefault(d, []).append(i)
    return out


def _other_side(model: Model, door, sector_vertex: int) -> int:
    a, b = (model.index[s] for s in door.sectors)
    return b if sector_vertex == a else a
