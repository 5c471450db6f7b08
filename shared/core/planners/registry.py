"""The registry of planners: a planner name to its function, selected by the stage
input's `planner` field.

Every planner is a pure function of the stage input (no I/O, no clock, no global random)
and returns the joint action in member order. `Planner.plan` runs the common preamble
(world check, "done" and "unreachable" detection) and the stall breaker for all of them.

- `game`: the paper's team game, solved exactly (shared.core.planners, unchanged).
- `game-time`: the same game with a time-aware cost: a Wait costs `WAIT_PENALTY` (2 cost
  units) for a robot that has somewhere to go (beyond the paper; shared.core.planners.horizon).
- `uncoordinated`: each robot takes the first operator of its min-cost path to its own
  nearest unexplored goal sector (Burgard et al. 2005's uncoordinated baseline).
- `greedy`: Burgard et al.'s coordinated greedy assignment: utility R minus path cost,
  one robot at a time, an assigned sector's utility lowered by R (shared.core.planners.baselines).
- `lookahead` / `lookahead-H`: the team game over a receding horizon of H stages (H = 2
  when not given; beyond the paper; shared.core.planners.horizon). `lookahead-1` is the game
  itself, and `canonical` names it "game" so its stage inputs and digests are the game's.
- `optimal`: the offline minimum of the team completion time for small worlds, replanned
  every stage (shared.core.planners.optimal).
- `route`: the team game whose I_D is each robot's remaining route: min-max routing of
  the whole team over the unexplored goal sectors in exact drive times, every robot taking
  the first operator of its route (beyond the paper; shared.core.planners.route).

The `game` field of the stage input ("team"/"selfish") applies to the `game` planner only.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

from shared.core.planners.base import PlannerFn

__all__ = ["PLANNERS", "REGISTRY", "parse_planner", "canonical", "resolve"]

# planner name -> (its module, its function); whole names, so tests/unit/test_architecture
# sees these imports
_WHERE: dict[str, tuple[str, str]] = {
    "game": ("shared.core.planners.game", "plan"),
    "game-time": ("shared.core.planners.horizon", "plan_game_time"),
    "uncoordinated": ("shared.core.planners.baselines", "plan_uncoordinated"),
    "greedy": ("shared.core.planners.baselines", "plan_greedy"),
    "lookahead": ("shared.core.planners.horizon", "plan_lookahead"),
    "optimal": ("shared.core.planners.optimal", "plan_optimal"),
    "route": ("shared.core.planners.route", "plan_route"),
}


class _Registry(Mapping[str, PlannerFn]):
    """Planner name -> function. A planner's module is imported the first time a stage
    names it: `game-time`, `lookahead`, `greedy`, `uncoordinated` and `route` use numpy,
    which an agent running `game` (or `optimal`) never loads."""

    def __getitem__(self, name: str) -> PlannerFn:
        mod, fn = _WHERE[name]
        return getattr(importlib.import_module(mod), fn)

    def __iter__(self) -> Iterator[str]:
        return iter(_WHERE)

    def __len__(self) -> int:
        return len(_WHERE)


REGISTRY: Mapping[str, PlannerFn] = _Registry()
PLANNERS = tuple(REGISTRY)
DEFAULT_HORIZON = 2
MAX_HORIZON = 4


def parse_planner(name: str) -> tuple[str, int]:
    """(kind, horizon) of a planner name; ValueError if it names no planner.

    "lookahead" is ("lookahead", 2), "lookahead-3" is ("lookahead", 3); the others have
    horizon 0.
    """
    if name in REGISTRY:
        return name, DEFAULT_HORIZON if name == "lookahead" else 0
    if name.startswith("lookahead-"):
        h = name[len("lookahead-"):]
        if h.isdigit() and str(int(h)) == h and 1 <= int(h) <= MAX_HORIZON:
            return "lookahead", int(h)
    raise ValueError(f"unknown planner {name!r}; use one of {', '.join(PLANNERS)} "
                     f"or lookahead-H with H in 1..{MAX_HORIZON}")


def canonical(name: str) -> str:
    """The name stage inputs carry: `lookahead-1` is `game`, `lookahead-2` is `lookahead`."""
    kind, h = parse_planner(name)
    if kind == "lookahead":
        return "game" if h == 1 else ("lookahead" if h == DEFAULT_HORIZON else name)
    return kind


def resolve(name: str) -> tuple[PlannerFn, int]:
    """(planner function, horizon) of a planner name; ValueError if it names no planner."""
    kind, h = parse_planner(name)
    return REGISTRY[kind], h
