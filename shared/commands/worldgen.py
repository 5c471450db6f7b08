"""`nashteam worldgen`: write a random world file (shared.core.worldgen), fixed by its seed.

The default layout, `office`, has corridors joined by spines into loops, rooms off them
with a corridor door each, second doors between neighbouring rooms and back doors into
the next corridor's rooms. `--layout grid|chain|comb|hall` draws other shapes (rooms
door to door with no corridor, rooms in a row, rooms between two corridors, rooms along
an open hall). Some doors are rarely open, clutter is random, the goal is every sector.
The file passes `nashteam world check`. It exits with status 0, or 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

from shared.errors import UsageError
from shared.core.worldgen import (LAYOUTS, generate_layout, rooms_for_vertices, to_json,
                                  vertex_count)

__all__ = ["configure", "run"]

_MAX_ROBOTS = 200  # a team beyond this is not what the planner or the wire is sized for


def configure(p: argparse.ArgumentParser) -> None:
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--rooms", type=int, metavar="N", help="number of rooms (>= 1)")
    size.add_argument("--vertices", type=int, metavar="V",
                      help="about this many graph vertices (sectors + doors) instead of --rooms "
                           "(office layout)")
    p.add_argument("--layout", choices=LAYOUTS, default="office",
                   help="the world's shape (default office: corridors with rooms off them)")
    p.add_argument("--seed", type=int, required=True, metavar="S", help="the random seed")
    p.add_argument("--robots", type=int, default=3, metavar="K", help="number of robots (default 3)")
    p.add_argument("--same-sector", action="store_true",
                   help="all robots start in one room (the nearest sectors when it is full)")
    p.add_argument("--back-door", type=float, default=None, metavar="P",
                   help="probability of a door into the room behind in the next corridor "
                        "block (office layout; default 0.2)")
    p.add_argument("--corridor", type=float, default=None, metavar="W",
                   help="the corridors' width in metres (office layout; default 2; 1 to 10)")
    p.add_argument("--name", default=None, help="world name (default <layout>-<N>r-s<S>)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write ('-': stdout)")


def run(args: argparse.Namespace) -> int:
    office = args.layout == "office"
    for flag, given, fix in (("--vertices", args.vertices is not None, "give --rooms"),
                             ("--back-door", args.back_door is not None, "leave it out"),
                             ("--corridor", args.corridor is not None, "leave it out")):
        if given and not office:
            raise UsageError(f"{flag} applies to the office layout only, not "
                             f"--layout {args.layout}; {fix}")
    rooms = args.rooms if args.rooms is not None else rooms_for_vertices(args.vertices)
    if rooms < 1 or rooms > 5000:
        raise UsageError(f"--rooms {rooms}: use 1..5000 rooms")
    if not 1 <= args.robots <= _MAX_ROBOTS:
        raise UsageError(f"--robots {args.robots}: give 1..{_MAX_ROBOTS} robots")
    back_door = 0.2 if args.back_door is None else args.back_door
    if not 0.0 <= back_door <= 1.0:
        raise UsageError(f"--back-door {back_door}: a probability is in [0, 1]")
    try:
        world = generate_layout(args.layout, rooms, args.seed, robots=args.robots,
                                same_sector=args.same_sector,
                                back_door=back_door if office else 0.0, name=args.name,
                                **({} if args.corridor is None else {"corridor": args.corridor}))
    except ValueError as e:
        raise UsageError(str(e)) from None
    text = json.dumps(to_json(world), indent=1) + "\n"
    if args.output == "-":
        sys.stdout.write(text)
    else:
        try:
            with open(args.output, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise UsageError(f"cannot write {args.output}: {e.strerror}") from None
        print(f"wrote {args.output}: {len(world.sectors)} sectors, {len(world.doors)} doors, "
              f"{vertex_count(world)} vertices, {len(world.robots)} robots", file=sys.stderr)
    return 0
