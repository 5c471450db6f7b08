"""Free (zero-energy) moves: admissible exactly when they explore or get the robot closer.

The paper's preconditions admit GoTo(S1, S2) whenever x_i = S1 and w(S1, S2) is finite;
from a point on the S1/S2 wall that GoTo has length 0 and costs no energy. The stage game
keeps such a move when it enters an unexplored goal sector or strictly lowers the mover's
D_min, and leaves it out otherwise (it could only tie with Wait: the portal hop).
"""

from __future__ import annotations

import pytest

from shared.core.actions import GT, Action
from shared.core.game import StageGame
from shared.core.logsim import simulate
from shared.core.model import Model
from shared.core.worldfile import load_world
from shared.core.world import Point

PAPER = load_world("paper-office")
M = Model(PAPER)
V = M.index
WALL_56 = Point(10.5, 1.0)  # on the S5/S6 wall, where GoTo(S5, S6) from S5's centre ends


def _options(vertex: str, unexplored: set[str], free_moves: str = "useful"):
    g = StageGame(M, [V[vertex]], [WALL_56], frozenset(V[u] for u in unexplored),
                  free_moves=free_moves)
    return {o.action: o for o in g.options[0]}


def test_a_free_move_into_an_unexplored_sector_is_admissible():
    opts = _options("s5", {"s6", "s7"})
    o = opts[Action(GT, V["s6"])]
    assert (o.energy, o.claim) == (0, V["s6"])


def test_a_free_move_that_lowers_d_min_is_admissible():
    # from S6 the way to S12 is back through S5 and D5,12
    unexplored = {"s12"}
    d = M.dmin(frozenset(V[u] for u in unexplored))
    assert d[V["s5"]] < d[V["s6"]]
    o = _options("s6", unexplored)[Action(GT, V["s5"])]
    assert (o.energy, o.claim, o.dist) == (0, -1, d[V["s5"]])


def test_a_free_move_that_gets_no_closer_is_left_out_and_kept_literally():
    unexplored = {"s7"}  # S7 is beyond S6: going back to S5 only moves away
    d = M.dmin(frozenset(V[u] for u in unexplored))
    assert d[V["s5"]] > d[V["s6"]]
    assert Action(GT, V["s5"]) not in _options("s6", unexplored)
    literal = _options("s6", unexplored, free_moves="all")
    assert literal[Action(GT, V["s5"])].energy == 0
    # and it is in the paper's precondition set
    assert Action(GT, V["s5"]) in M.actions(V["s6"])


def test_a_move_with_positive_energy_is_never_left_out_for_being_free():
    opts = _options("s6", {"s7"})
    assert Action(GT, V["s7"]) in opts and opts[Action(GT, V["s7"])].energy > 0


def test_unknown_free_moves_setting_is_refused():
    with pytest.raises(ValueError, match="free_moves"):
        _options("s6", {"s7"}, free_moves="none")


def test_robot_on_the_s5_s6_wall_goes_back_for_s12():
    """Issue 13's first case: robots start in S5, S10, S1. Robot 1 goes GT(S6) at stage 1
    (ending on the S5/S6 wall) and at stage 2 the paper's model takes the free GT(S5)
    (I = -35.147) rather than waiting (I = -32.709)."""
    import dataclasses

    from shared.core.world import RobotStart

    starts = tuple(RobotStart(i + 1, s, PAPER.sector(s).centre)
                   for i, s in enumerate(("s5", "s10", "s1")))
    w = dataclasses.replace(PAPER, robots=starts)
    run = simulate(w, "sync")
    assert run.stages[0].labels[0] == "GT(S6)"
    assert run.stages[1].positions[0] == pytest.approx(WALL_56)
    assert run.stages[1].labels[0] == "GT(S5)"
    assert run.stages[1].cost == pytest.approx(-35.1471, abs=1e-4)
    assert run.status == "complete"
