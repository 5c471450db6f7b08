"""The four elementary operators as values, their canonical order and the paper's notation."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["FD", "TD", "GT", "W", "Action", "WAIT"]

FD, GT, TD, W = "FD", "GT", "TD", "W"
_OP_ORDER = {FD: 0, GT: 1, TD: 2, W: 3}


class Action(NamedTuple):
    """An operator with its arguments as vertex indices.

    op: FD (FindDoor(door)), TD (TraverseDoor(door, sector)), GT (GoTo(from, to)) or W.
    target: the vertex the robot is in when the action has finished (x^{n+1}, eq. 6);
    for W it is -1 and the robot stays where it is.
    """

    op: str
    target: int

    @property
    def rank_key(self) -> tuple[int, int]:
        """Canonical order within one robot's action set."""
        return (_OP_ORDER[self.op], self.target)

    @property
    def is_wait(self) -> bool:
        return self.op == W


WAIT = Action(W, -1)
