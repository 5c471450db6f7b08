"""`nashteam keys --out DIR`: the key files of one run of a team, one per role.

Every process of a separately launched team takes its role's file (`--key-file
DIR/<role>.key`; the deploy scripts with KEY_DIR=DIR); `nashteam run` makes its own for
every run and needs none. Each file holds only its role's keys (shared.wire.auth), mode
0600: give each host only the files of the roles it runs. A new run (a new run id) is a
new `nashteam keys`: what was recorded under the old keys cannot end or steer it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="folder to write into")
    p.add_argument("--team", default="default", help="team name (default: default)")
    p.add_argument("--world", default="paper-office",
                   help="bundled world name or file: one agent role per robot (default paper-office)")


def run(args: argparse.Namespace) -> int:
    from shared.core.worldfile import load_world
    from shared.errors import UsageError
    from shared.wire.auth import TeamKeys, write_key_files
    from shared.wire.keys import check_id

    try:
        check_id(args.team, "team")
    except ValueError as e:
        raise UsageError(f"--team: {e}") from None
    world = load_world(args.world)
    keys = TeamKeys.fresh(args.team, [r.id for r in world.robots])
    try:
        args.out.mkdir(mode=0o700, parents=True, exist_ok=True)
        written = write_key_files(keys, args.out)
    except OSError as e:
        raise UsageError(f"--out {args.out}: cannot write there ({e.strerror or e})") from None
    for p in written:
        print(p)
    print(f"team {args.team}, run {keys.run}: {len(written)} key files", flush=True)
    return 0
