"""What the paper leaves open: bodies in the way and actions that keep failing.

Pure functions of a world and a stage input, shared by the planner replicas and the
coordinator so that both see the same graph (docs/protocol.md, "Contention and
failures"). With no bodies and no failures they change nothing.
"""

from __future__ import annotations

import math

from shared.core.model import TRIES
from shared.core.stage import StageInput
from shared.core.world import World

__all__ = ["edge_failures", "blocking_doors"]


def blocking_doors(world: World, stage: StageInput) -> tuple[str, ...]:
    """Doors with a body (a robot that left the team) inside their disc, in door order."""
    r = world.params.robot_diameter / 2.0
    out = []
    for d in world.doors:
        if any(math.hypot(b.position[0] - d.cx, b.position[1] - d.cy) < d.radius + r
               for b in stage.bodies):
            out.append(d.id)
    return tuple(out)


def edge_failures(world: World, stage: StageInput) -> tuple[tuple[str, str, int], ...]:
    """The failure count of every edge the stage's graph must weigh or leave out, sorted.

    The stage's learned timeouts, plus, for a door a body stands in, its entries from
    both sides at TRIES (left out: nobody may enter until the door is seen clear; a robot
    already inside may still leave).
    """
    out = {(a, b): c for a, b, c in stage.blocked}
    for did in blocking_doors(world, stage):
        for sid in world.door(did).sectors:
            out[(sid, did)] = max(out.get((sid, did), 0), TRIES)
    return tuple(sorted((a, b, c) for (a, b), c in out.items()))
