"""The planners behind `Planner.plan`, selected by the stage input's `planner` field.

Every planner is a pure function of the stage input (no I/O, no clock, no global random)
and returns the joint action in member order. `Planner.plan` runs the common preamble
(world check, "done" and "unreachable" detection) and the stall breaker for all of them.

- `game`: the paper's team game, solved exactly (shared.planner, unchanged).
- `game-time`: the same game with a time-aware cost: a Wait costs `WAIT_PENALTY` (2 cost
  units) for a robot that has somewhere to go (beyond the paper; shared.planners.horizon).
- `uncoordinated`: each robot takes the first operator of its min-cost path to its own
  nearest unexplored goal sector (Burgard et al. 2005's uncoordinated baseline).
- `greedy`: Burgard et al.'s coordinated greedy assignment: utility R minus path cost,
  one robot at a time, an assigned sector's utility lowered by R (shared.planners.baselines).
- `lookahead` / `lookahead-H`: the team game over a receding horizon of H stages (H = 2
  when not given; beyond the paper; shared.planners.horizon). `lookahead-1` is the game
  itself, and `canonical` names it "game" so its stage inputs and digests are the game's.
- `optimal`: the offline minimum of the team completion time for small worlds, replanned
  every stage (shared.planners.optimal).

The `game` field of the stage input ("team"/"selfish") applies to the `game` planner only.
"""

from __future__ import annotations

from shared.actions import WAIT, Action
from shared.game import StageGame
from shared.model import Model

__all__ = ["PLANNERS", "parse_planner", "canonical", "plan_other", "step_toward"]

PLANNERS = ("game", "game-time", "uncoordinated", "greedy", "lookahead", "optimal")
DEFAULT_HORIZON = 2
MAX_HORIZON = 4


def parse_planner(name: str) -> tuple[str, int]:
    """(kind, horizon) of a planner name; ValueError if it names no planner.

    "lookahead" is ("lookahead", 2), "lookahead-3" is ("lookahead", 3); the others have
    horizon 0.
    """
    if name in PLANNERS:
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


def step_toward(m: Model, v: int, u: int) -> Action:
    """The first operator of the min-cost path from vertex v to vertex u (Wait if none)."""
    step = m.first_step(v, u)
    if step is None:
        return WAIT
    return next(a for a in m.actions(v) if a.target == step)


def plan_other(planner, stage, m: Model, game: StageGame, verts: list[int],
               unexplored: frozenset[int]) -> tuple[tuple[Action, ...], int | None, str]:
    """(joint action, cost, status) of a non-`game` planner; status "stall" asks
    `Planner.plan` to apply the stall breaker.

    `cost` is the planner's own objective where it has one (game-time, lookahead), else
    the paper's team cost I of the chosen joint action (uncoordinated, greedy), None for
    `optimal`.
    """
    from shared.planner import OK, PlanError, STALL
    from shared.planners import baselines, horizon, optimal

    try:
        kind, h = parse_planner(stage.planner)
    except ValueError as e:
        raise PlanError(str(e)) from None
    if kind == "game-time":
        acts, cost, stall = horizon.plan_game_time(game, planner.solver)
    elif kind == "lookahead":
        acts, cost, stall = horizon.plan_lookahead(m, game, stage.energy, h)
    elif kind == "uncoordinated":
        acts = baselines.uncoordinated(m, verts, unexplored)
        cost, stall = baselines.team_cost_of(game, acts), False
    elif kind == "greedy":
        acts = baselines.greedy(m, verts, unexplored)
        cost, stall = baselines.team_cost_of(game, acts), False
    elif kind == "optimal":
        try:
            acts = optimal.plan_optimal(m, verts, [x.position for x in stage.members], unexplored)
        except optimal.TooLarge as e:
            raise PlanError(str(e)) from None
        cost, stall = None, False
    else:  # pragma: no cover - parse_planner knows every kind
        raise PlanError(f"planner {kind!r} is not dispatched")
    if all(a.is_wait for a in acts):
        stall = True
    return tuple(acts), cost, STALL if stall else OK
