"""The comparison rule: how every replica turns real-valued costs into exact integers.

Every cost term (an eq. (2) edge weight, an action's energy, the reward R, a straight
path length) is computed once in float64 and quantised to an integer number of
nano-units, `q(x) = round(x * 1e9)` (round half to even). From then on costs are only
added and compared as Python integers, which is exact, associative and the same on
every machine, so two replicas given the same stage input compare the same integers.

Ties are real ties of those integers, broken by one canonical order (see
`shared.core.game`): fewest Waits, then robot 1's action first, robot 2's next, and so on,
each robot's actions ranked FindDoor by door, GoTo by sector, TraverseDoor by sector,
Wait last (vertex order = file order).

Positions and door beliefs enter the stage input already quantised (micrometres and
parts per million), so every replica starts from bit-identical floats.
"""

from __future__ import annotations

__all__ = ["COST_UNIT", "q", "POS_UNIT", "qpos", "unqpos", "PROB_UNIT", "qprob", "unqprob",
           "as_cost"]

COST_UNIT = 1e-9
POS_UNIT = 1e-6
PROB_UNIT = 1e-6


def q(x: float) -> int:
    """A cost in integer nano-units."""
    return round(x * 1_000_000_000)


def as_cost(n: int) -> float:
    """Integer nano-units back to cost units, for display only."""
    return n / 1_000_000_000


def qpos(x: float) -> int:
    """A coordinate in integer micrometres."""
    return round(x * 1_000_000)


def unqpos(n: int) -> float:
    return n / 1_000_000


def qprob(p: float) -> int:
    """A probability in integer parts per million."""
    return round(p * 1_000_000)


def unqprob(n: int) -> float:
    return n / 1_000_000
