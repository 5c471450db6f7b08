"""Planners: the paper's team game and the others, behind one interface (`base`), one
registry (`registry`) and one replica (`replica.Planner`) that runs any of them."""

from shared.core.planners.base import (DONE, OK, STALL, UNREACHABLE, Choice, Context, Plan,
                                       PlanError, PlannerFn, step_toward)
from shared.core.planners.registry import PLANNERS, canonical, parse_planner, resolve
from shared.core.planners.replica import Planner

__all__ = ["Planner", "Plan", "PlanError", "Context", "Choice", "PlannerFn", "OK", "STALL",
           "DONE", "UNREACHABLE", "PLANNERS", "canonical", "parse_planner", "resolve",
           "step_toward"]
