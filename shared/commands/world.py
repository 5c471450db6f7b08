"""`nashteam world`: check world files and list the bundled ones.

`nashteam world check FILE_OR_NAME...` validates every world given and reports all
of them: one `ok` line per valid world on stdout, every issue of every invalid world on
stderr as `<file>: <json path>: <what is wrong>; <what would be right>`. It exits
with status 0 when all are valid, 2 otherwise. `nashteam world list` prints the
bundled worlds, one line each.
"""

from __future__ import annotations

import argparse
import sys

from shared.core.world import World
from shared.core.worldfile import WorldError, bundled_worlds, load_world, parse_world, resolve_world

__all__ = ["configure", "run", "summary"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the `check` and `list` sub-subcommands to `nashteam world`."""
    sub = parser.add_subparsers(dest="world_command", metavar="ACTION",
                                parser_class=type(parser))
    check = sub.add_parser("check", help="validate world files or bundled world names",
                           description="Validate world files (paths) or bundled worlds (names); "
                           "report every problem found. Exit status 0 if all are valid, 2 if not.")
    check.add_argument("worlds", nargs="+", metavar="FILE_OR_NAME",
                       help="a world file path or a bundled world name")
    sub.add_parser("list", help="list the bundled worlds",
                   description="List the worlds shipped with nashteam, one line each.")


def run(args: argparse.Namespace) -> int:
    """Run `world check` or `world list`; return the exit status."""
    if args.world_command == "check":
        return _check(args.worlds)
    if args.world_command == "list":
        return _list()
    print("nashteam world: say what to do: check FILE_OR_NAME... | list", file=sys.stderr)
    return 2


def summary(world: World) -> str:
    """One line counting the world's sectors, doors, links and robots, and naming its goal."""
    goal = "all" if set(world.goal) == {s.id for s in world.sectors} else ",".join(world.goal)
    return (f"{len(world.sectors)} sectors, {len(world.doors)} doors, {len(world.links)} links, "
            f"{len(world.robots)} robots, goal {goal}")


def _check(names: list[str]) -> int:
    bad = 0
    for name in names:
        try:
            label, text = resolve_world(name)
            world = parse_world(text, label)
        except WorldError as e:
            bad += 1
            for issue in e.issues:
                print(issue, file=sys.stderr)
            continue
        print(f"ok {label}: {summary(world)}")
    if bad:
        print(f"nashteam world check: {bad} of {len(names)} world"
              f"{'s' if len(names) != 1 else ''} invalid", file=sys.stderr)
        return 2
    return 0


def _list() -> int:
    status = 0
    names = bundled_worlds()
    width = max((len(n) for n in names), default=0)
    for name in names:
        try:
            world = load_world(name)
        except WorldError as e:
            status = 2
            for issue in e.issues:
                print(issue, file=sys.stderr)
            continue
        about = " ".join(world.description.split())
        if len(about) > 72:
            about = about[:69].rstrip() + "..."
        print(f"{name:<{width}}  {summary(world)}" + (f" - {about}" if about else ""))
    return status
