"""The `nashteam` command: one entry point, one subcommand per role or tool.

Each subcommand lives in its own module exposing `configure(parser)` and
`run(args) -> int`; this module only dispatches. Errors the user can fix are printed
as one clear message with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from shared.errors import UsageError

__all__ = ["main", "SUBCOMMANDS", "UsageError"]

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("shared.commands.plan", "play the logical simulator and print the operator table"),
    "solve": ("shared.commands.solve", "solve one stage input file and print its digests"),
    "world": ("shared.commands.world", "validate and list world files"),
    "worldsim": ("shared.commands.worldsim", "run the physics, sensing and localisation process"),
    "posebridge": ("shared.commands.posebridge",
                   "run the team's worldsim role for real ROS 2 robots: their poses, localised"),
    "agent": ("shared.commands.agent", "run one robot: behaviour controller and planner replica"),
    "coordinator": ("shared.commands.coordinator", "run the thin coordinator"),
    "run": ("shared.commands.run", "run a whole team: worldsim, coordinator and one agent per robot"),
    "inspect": ("shared.commands.inspect", "query a running team by key expression and print its state"),
    "view": ("shared.commands.view", "draw the office and the team live from Zenoh"),
    "record": ("shared.commands.record", "record every sample under the team's key expression"),
    "replay": ("shared.commands.replay", "publish a recording again"),
    "report": ("shared.commands.report", "make the reports of a run from its recording"),
    "router": ("shared.commands.router", "run a Zenoh router (no zenohd needed)"),
    "worldgen": ("shared.commands.worldgen", "generate a random office world file"),
    "keys": ("shared.commands.keys", "write the key files of one run of a team (one per role)"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    p = _Parser(prog="nashteam", description="Game-theoretic multi-robot exploration over Zenoh.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (spec, help_) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        if only is None or only == name:
            importlib.import_module(spec).configure(sp)
            sp.set_defaults(_spec=spec)
    return p


def main(argv: list[str] | None = None) -> int:
    from shared.wire.runtime import bind_to_parent

    bind_to_parent()  # a supervised child never outlives its supervisor
    try:
        return _main(sys.argv[1:] if argv is None else argv)
    except KeyboardInterrupt:  # interrupted while still starting up
        return 130


def _main(argv: list[str]) -> int:
    only = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    p = build_parser(only)
    args = p.parse_args(argv)
    if not getattr(args, "_spec", None):
        p.print_help(sys.stderr)
        return 2
    mod = importlib.import_module(args._spec)
    from shared.core.worldfile import WorldError

    try:
        return int(mod.run(args) or 0)
    except WorldError as e:
        print(f"nashteam {args.command}: invalid world:", file=sys.stderr)
        for issue in e.issues:
            print(f"  {issue}", file=sys.stderr)
        return 2
    except UsageError as e:
        print(f"nashteam {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
