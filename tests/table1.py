"""Table 1 of Skrzypczyk (2004), read from its one copy, tests/data/table1.json.

`ROWS` are the synchronous stages (robots 1..3 of the paper office); `COLUMNS` is each
robot's operator sequence with consecutive Waits merged (a Wait never finishes, so in
event stages and in live runs it is one carried-on action).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["ROWS", "COSTS", "VERTICES_BEFORE", "POSITIONS_BEFORE", "ROBOTS", "COLUMNS",
           "merge_waits"]

_DOC = json.loads((Path(__file__).parent / "data" / "table1.json").read_text(encoding="utf-8"))

ROBOTS: tuple[int, ...] = tuple(_DOC["robots"])
ROWS: list[list[str]] = _DOC["rows"]
COSTS: list[float] = _DOC["costs"]
VERTICES_BEFORE: list[list[str]] = _DOC["vertices_before"]
POSITIONS_BEFORE: list[list[tuple[float, float]]] = [[tuple(p) for p in row]
                                                     for row in _DOC["positions_before"]]


def merge_waits(column: list[str]) -> list[str]:
    """Consecutive Waits as one."""
    out: list[str] = []
    for lab in column:
        if not (lab == "W()" and out and out[-1] == "W()"):
            out.append(lab)
    return out


COLUMNS: dict[int, list[str]] = {r: merge_waits([row[k] for row in ROWS])
                                 for k, r in enumerate(ROBOTS)}
