"""Solvers of one stage game: brute force (reference), exact assignment, selfish dynamics.

`solve_brute` and `solve_exact` return the same profile on every instance: the minimum
of the comparison rule (team cost, then fewest Waits, then robots' action ranks
lexicographically, robot 1 first). `solve_selfish` returns a pure Nash equilibrium of
the selfish variant found by best-response dynamics.
"""

from __future__ import annotations

import itertools
import math

from shared.core.game import Profile, StageGame

__all__ = ["solve_brute", "solve_exact", "solve_selfish", "SOLVERS", "SolverError"]

_EXACT_LIMIT = 2**50  # integer costs up to this are exact in float64 with room to spare
SMALL_GROUP = 256  # competing groups with at most this many joint options are enumerated


class SolverError(Exception):
    """A stage the solver cannot handle exactly (costs beyond float64's exact range)."""


def solve_brute(game: StageGame) -> Profile:
    """Enumerate every joint action (eq. 13) and keep the first minimum in canonical order."""
    costs, waits, claims = game.cost_of, game.wait_of, game.claim_of
    R = game.R
    best = None
    best_key = None
    ranges = [range(len(row)) for row in costs]
    for prof in itertools.product(*ranges):
        c = 0
        w = 0
        seen = set()
        for i, k in enumerate(prof):
            c += costs[i][k]
            w += waits[i][k]
            s = claims[i][k]
            if s >= 0:
                seen.add(s)
        key = (c - R * len(seen), w)
        if best_key is None or key < best_key:  # product order is the lexicographic tie-break
            best_key, best = key, prof
    return tuple(best)


def solve_exact(game: StageGame) -> Profile:
    """The team minimum as rectangular assignments, canonical on ties.

    The team cost is sum_i c_i(a_i) - R * |distinct unexplored sectors entered|, so the
    minimum is an assignment of robots to columns: one per unexplored goal sector (the
    robot entering it collects R) plus one private dummy per robot (its best action with
    no reward). Costs are scaled by (N + 1) and a Wait adds 1, so the assignment also
    minimises the number of Waits. Robots that can compete for no sector are solved
    alone; each group of competing robots is solved as an assignment (`min_assignment`,
    exact in integers; any optimum will do) and then made canonical by fixing robots in id order to their lowest-ranked action that
    keeps the optimum (checked exactly, pruned by a lower bound).
    """
    return _Exact(game).solve()


class _Exact:
    def __init__(self, game: StageGame):
        self.game = game
        self.W = W = game.n + 1
        self.RW = RW = game.R * W
        self.K = K = [[c * W + w for c, w in zip(cs, ws)]
                      for cs, ws in zip(game.cost_of, game.wait_of)]
        self.claim = game.claim_of
        self.base: list[int] = []
        # lowest value a robot can reach at all, ignoring competition (for the bound)
        self.best_any: list[int] = []
        self.cand: list[dict[int, int]] = []  # robot -> {sector: option index} worth competing for
        for ks, cs in zip(K, self.claim):
            kb = min(ks)
            self.base.append(ks.index(kb))  # index() finds the lowest on ties
            cand: dict[int, int] = {}
            lim = kb + RW
            for j, s in enumerate(cs):
                if s >= 0 and ks[j] <= lim and (s not in cand or ks[j] < ks[cand[s]]):
                    cand[s] = j  # on equal values the lower index, seen first, stays
            self.cand.append(cand)
            self.best_any.append(min([kb] + [ks[j] - RW for j in cand.values()]))
        hi = max(map(max, K), default=0) + RW  # costs are >= 0, so K is too
        if hi >= _EXACT_LIMIT:
            raise SolverError(f"costs up to {hi} nano-units exceed the exact range {_EXACT_LIMIT}")

    def solve(self) -> Profile:
        profile = list(self.base)
        for comp in self._components():
            if len(comp) == 1:  # competes with nobody: its own best value, lowest index
                i = comp[0]
                if self.cand[i]:
                    vals = [k - self.RW if s >= 0 else k for k, s in zip(self.K[i], self.claim[i])]
                    profile[i] = vals.index(min(vals))
                continue
            if math.prod(len(self.K[i]) for i in comp) <= SMALL_GROUP:
                chosen = self._enumerate(comp)
            else:
                chosen = self._solve_component(comp)
            for i, k in chosen.items():
                profile[i] = k
        return tuple(profile)

    def _enumerate(self, comp: list[int]) -> dict[int, int]:
        """A small group by enumeration: the first minimum in product (= canonical) order.

        Options entering sectors outside the group's competition cannot double-count a
        reward into the minimum: they are worse than the robot's dummy even with it.
        """
        K, claim, RW = self.K, self.claim, self.RW
        best, best_v = None, None
        for prof in itertools.product(*(range(len(K[i])) for i in comp)):
            v = 0
            seen = set()
            for i, j in zip(comp, prof):
                v += K[i][j]
                if claim[i][j] >= 0:
                    seen.add(claim[i][j])
            v -= RW * len(seen)
            if best_v is None or v < best_v:
                best_v, best = v, prof
        return dict(zip(comp, best))

    def _components(self) -> list[list[int]]:
        parent = list(range(self.game.n))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        owner: dict[int, int] = {}
        for i, cand in enumerate(self.cand):
            for s in cand:
                if s in owner:
                    a, b = find(i), find(owner[s])
                    if a != b:
                        parent[max(a, b)] = min(a, b)
                else:
                    owner[s] = i
        groups: dict[int, list[int]] = {}
        for i in range(self.game.n):
            groups.setdefault(find(i), []).append(i)
        return list(groups.values())

    def _assign(self, rows: list[int], taken: frozenset[int]) -> tuple[int, dict[int, int]]:
        """Optimal value and options of `rows` when the sectors in `taken` pay no reward."""
        if not rows:
            return 0, {}
        cols = sorted({s for i in rows for s in self.cand[i] if s not in taken})
        col_of = {s: c for c, s in enumerate(cols)}
        m, nc = len(rows), len(cols)
        M: list[list[int | None]] = [[None] * (nc + m) for _ in range(m)]
        pick: dict[tuple[int, int], int] = {}
        for r, i in enumerate(rows):
            for s, j in self.cand[i].items():
                if s in col_of:
                    M[r][col_of[s]] = self.K[i][j] - self.RW
                    pick[(r, col_of[s])] = j
            M[r][nc + r] = self.K[i][self.base[i]]
        total = 0
        out = {}
        for r, c in enumerate(min_assignment(M)):
            i = rows[r]
            if c >= nc:
                out[i] = self.base[i]
                total += self.K[i][self.base[i]]
            else:
                j = pick[(r, c)]
                out[i] = j
                total += self.K[i][j] - self.RW
        return total, out

    def _value(self, i: int, j: int, taken: frozenset[int]) -> tuple[int, frozenset[int]]:
        s = self.claim[i][j]
        if s >= 0 and s not in taken:
            return self.K[i][j] - self.RW, taken | {s}
        return self.K[i][j], taken

    def _solve_component(self, comp: list[int]) -> dict[int, int]:
        taken: frozenset[int] = frozenset()
        fixed = 0
        value, current = self._assign(comp, taken)
        target = value
        chosen: dict[int, int] = {}
        for pos, i in enumerate(comp):
            rest = comp[pos + 1:]
            rest_bound = sum(self.best_any[r] for r in rest)
            cur = current[i]
            for j in range(cur):
                c, taken_j = self._value(i, j, taken)
                if fixed + c + rest_bound > target:
                    continue
                v, sol = self._assign(rest, taken_j)
                if fixed + c + v == target:
                    chosen[i] = j
                    fixed += c
                    taken = taken_j
                    current = sol
                    break
            else:
                c, taken_j = self._value(i, cur, taken)
                chosen[i] = cur
                fixed += c
                if any(self.claim[r][current[r]] in taken_j - taken for r in rest):
                    # i now holds a sector another robot was paid for: re-solve the rest
                    # (the reward is counted once either way, so the optimum stays)
                    v, current = self._assign(rest, taken_j)
                    if fixed + v != target:
                        raise SolverError("canonicalisation lost the optimum")
                taken = taken_j
        return chosen


def min_assignment(cost: list[list[int | None]]) -> list[int]:
    """A minimum-cost assignment of every row to a distinct column (rows <= columns),
    None marking a forbidden pair; the column of each row. Exact integer arithmetic
    (the shortest-augmenting-path Hungarian method with potentials), so its total equals
    scipy's linear_sum_assignment's on the same matrix (tests/unit/test_light.py); the
    caller needs any one minimum, not scipy's. Assumes a complete assignment exists."""
    n, m = len(cost), len(cost[0]) if cost else 0
    u, v = [0] * (n + 1), [0] * (m + 1)
    row_of = [0] * (m + 1)  # column j (1-based) -> its row (1-based), 0 if free
    for i in range(1, n + 1):
        row_of[0], j0 = i, 0
        low, way, used = [None] * (m + 1), [0] * (m + 1), [False] * (m + 1)
        while row_of[j0]:
            used[j0] = True
            i0, delta, j1 = row_of[j0], None, 0
            row = cost[i0 - 1]
            for j in range(1, m + 1):
                if used[j] or row[j - 1] is None:
                    continue
                cur = row[j - 1] - u[i0] - v[j]
                if low[j] is None or cur < low[j]:
                    low[j], way[j] = cur, j0
            for j in range(1, m + 1):
                if not used[j] and low[j] is not None and (delta is None or low[j] < delta):
                    delta, j1 = low[j], j
            for j in range(m + 1):
                if used[j]:
                    u[row_of[j]] += delta
                    v[j] -= delta
                elif low[j] is not None:
                    low[j] -= delta
            j0 = j1
        while j0:
            j1 = way[j0]
            row_of[j0] = row_of[j1]
            j0 = j1
    out = [0] * n
    for j in range(1, m + 1):
        if row_of[j]:
            out[row_of[j] - 1] = j - 1
    return out


def solve_selfish(game: StageGame, max_rounds: int = 10_000) -> Profile:
    """A pure Nash equilibrium of the selfish game by best-response dynamics.

    Each robot minimises its own E_i + D_min,i - R/k. Start: every robot's best action
    as if alone; then robots in id order switch to their best response (lowest rank on
    ties) whenever it is strictly better, until nobody moves. The reward sharing is a
    congestion game with Rosenthal's potential, so the dynamics terminate.
    """
    n = game.n
    prof = []
    for row in game.options:
        prof.append(min(range(len(row)),
                        key=lambda j, row=row: (row[j].cost - (game.R if row[j].claim >= 0 else 0), j)))
    profile = tuple(prof)
    for _ in range(max_rounds):
        moved = False
        for i in range(n):
            cur = game.own_cost(i, profile)
            best_j, best_c = profile[i], cur
            for j in range(len(game.options[i])):
                alt = profile[:i] + (j,) + profile[i + 1:]
                c = game.own_cost(i, alt)
                if c < best_c or (c == best_c and j < best_j and c < cur):
                    best_j, best_c = j, c
            if best_c < cur:
                profile = profile[:i] + (best_j,) + profile[i + 1:]
                moved = True
        if not moved:
            return profile
    raise SolverError("best-response dynamics did not settle")


SOLVERS = {"brute": solve_brute, "exact": solve_exact}
