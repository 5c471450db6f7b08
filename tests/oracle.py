"""An independent derivation of the paper's exploration game, straight from the equations.

It reads a world file (`nashteam-world` JSON, docs/world-format.md) itself and imports
nothing of the project: only json, math, itertools and numpy (tests/unit/test_oracle.py
checks that by reading this file's imports). Everything below is written from the
paper's text (eqs. 2, 5-13 and the operators' preconditions) and the reconstruction's
semantics (/work/shared/paper/office-reconstruction.json: operator end points, physical
energy, topological D_min, R/k, synchronous and event-driven stages, the stall breaker,
the tie-break), in floats, with the reconstruction's tie tolerance (1e-9 relative).

The only project conventions it follows are the ones that define a stage's input:
positions enter each stage in micrometres and door probabilities in parts per million,
and event-mode finishers are compared in nano-metres.

`solve_stage` returns, for one stage, the canonical minimum of I over the game's
admissible set and also the minimum over the paper's literal set (every action the
preconditions allow), so a test can check that the free-move rule never changes a
stage's minimum. `play` runs a whole exploration.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np

TIE = 1e-9  # relative tie tolerance of the reconstruction ("solution")


class World:
    """The world file as plain lists: vertices are sectors then doors, in file order."""

    def __init__(self, path):
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        p = doc["parameters"]
        self.a = float(p["a"])
        self.R = float(p["R"])
        self.clearance = float(p.get("portal_clearance", 0.5))
        self.sectors = []  # (id, name, xmin, ymin, xmax, ymax, clutter)
        for s in doc["sectors"]:
            x0, y0, x1, y1 = (float(v) for v in s["rect"])
            self.sectors.append((s["id"], s.get("name", s["id"]), x0, y0, x1, y1,
                                 float(s.get("clutter", 0.0))))
        self.doors = []  # (id, name, cx, cy, r, o, (sector index, sector index))
        sidx = {s[0]: i for i, s in enumerate(self.sectors)}
        for d in doc.get("doors", []):
            o = round(float(d["open_probability"]) * 1_000_000) / 1_000_000  # ppm, as staged
            self.doors.append((d["id"], d.get("name", d["id"]), float(d["centre"][0]),
                               float(d["centre"][1]), float(d.get("radius", p["door_radius"])),
                               o, (sidx[d["sectors"][0]], sidx[d["sectors"][1]])))
        self.links = [(sidx[a], sidx[b]) for a, b in doc.get("links", [])]
        self.ns = len(self.sectors)
        self.n = self.ns + len(self.doors)
        self.ids = [s[0] for s in self.sectors] + [d[0] for d in self.doors]
        self.names = [s[1] for s in self.sectors] + [d[1] for d in self.doors]
        goal = doc.get("goal", "all")
        self.goal = set(range(self.ns)) if goal == "all" else {sidx[g] for g in goal}
        self.robots = []  # (id, start sector index, (x, y)), sorted by id
        for r in sorted(doc["robots"], key=lambda r: r["id"]):
            i = sidx[r["start"]]
            _, _, x0, y0, x1, y1, _ = self.sectors[i]
            pos = r.get("position", [(x0 + x1) / 2.0, (y0 + y1) / 2.0])
            self.robots.append((r["id"], i, (float(pos[0]), float(pos[1]))))
        self._build()

    # ---- the eq. (2) digraph ------------------------------------------------

    def centre(self, v):
        if v < self.ns:
            _, _, x0, y0, x1, y1, _ = self.sectors[v]
            return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
        d = self.doors[v - self.ns]
        return (d[2], d[3])

    def _build(self):
        self.factor = {}  # (i, j) -> the factor multiplying L in eq. (2)
        for j, (_, _, _, _, _, o, pair) in enumerate(self.doors):
            dv = self.ns + j
            for s in pair:
                c = self.sectors[s][6]
                self.factor[(s, dv)] = (1.0 + c) * (1.0 + math.exp(-self.a * o))  # S -> D
                self.factor[(dv, s)] = (1.0 / o) * (1.0 + c)  # D -> S
        for s1, s2 in self.links:
            f = 1.0 + 0.5 * (self.sectors[s1][6] + self.sectors[s2][6])  # S -> S'
            self.factor[(s1, s2)] = self.factor[(s2, s1)] = f
        self.w = np.full((self.n, self.n), math.inf)
        for (i, j), f in self.factor.items():
            (xi, yi), (xj, yj) = self.centre(i), self.centre(j)
            self.w[i, j] = math.sqrt((xj - xi) ** 2 + (yj - yi) ** 2) * f
        # eq. (10): min-cost paths, Floyd-Warshall
        d = self.w.copy()
        np.fill_diagonal(d, 0.0)
        for k in range(self.n):
            d = np.minimum(d, d[:, k:k + 1] + d[k:k + 1, :])
        self.dist = d

    def dmin(self, v, unexplored):
        """Eq. (11): cost from v to the nearest unexplored goal sector (0 if none left)."""
        if not unexplored:
            return 0.0
        return min(self.dist[v, u] for u in unexplored)

    # ---- A_i(x_i) from the preconditions (eq. 5) ------------------------------

    def actions(self, v):
        """(op, target) in canonical order: FD by door, GT by sector, TD by sector, W."""
        acts = []
        if v < self.ns:
            acts += [("FD", j) for j in range(self.ns, self.n) if math.isfinite(self.w[v, j])]
            acts += [("GT", j) for j in range(self.ns) if j != v and math.isfinite(self.w[v, j])]
        else:
            acts += [("TD", j) for j in range(self.ns) if math.isfinite(self.w[v, j])]
        return acts + [("W", v)]

    def label(self, v, act):
        op, t = act
        if op == "W":
            return "W()"
        if op == "TD":
            return f"TD({self.names[v]},{self.names[t]})"
        return f"{op}({self.names[t]})"

    # ---- operator end points (reconstruction: termination) --------------------

    def _wall(self, s1, s2):
        """The segment two sectors share: ('h', y, x_lo, x_hi) or ('v', x, y_lo, y_hi)."""
        a, b = self.sectors[s1][2:6], self.sectors[s2][2:6]  # (xmin, ymin, xmax, ymax)
        for top, bottom in ((a, b), (b, a)):
            lo, hi = max(a[0], b[0]), min(a[2], b[2])
            if top[1] == bottom[3] and hi > lo:
                return ("h", top[1], lo, hi)
        for right, left in ((a, b), (b, a)):
            lo, hi = max(a[1], b[1]), min(a[3], b[3])
            if right[0] == left[2] and hi > lo:
                return ("v", right[0], lo, hi)
        raise ValueError(f"sectors {self.ids[s1]} and {self.ids[s2]} share no wall")

    def end_point(self, v, act, p):
        op, t = act
        if op == "W":
            return p
        if op == "FD":  # drive at the door's centre, stop on the rim of its disc
            _, _, cx, cy, r, _, _ = self.doors[t - self.ns]
            dx, dy = p[0] - cx, p[1] - cy
            L = math.sqrt(dx * dx + dy * dy)
            return p if L <= r else (cx + r * dx / L, cy + r * dy / L)
        if op == "TD":  # to where the disc is left on the target side, along the normal
            _, _, cx, cy, r, _, pair = self.doors[v - self.ns]
            axis, at, _, _ = self._wall(*pair)
            tx, ty = self.centre(t)
            if axis == "h":
                return (cx, cy + (r if ty > at else -r))
            return (cx + (r if tx > at else -r), cy)
        # GT: the portal point, the nearest point of the shared wall kept `clearance` from its ends
        axis, at, lo, hi = self._wall(v, t)
        lo, hi = lo + self.clearance, hi - self.clearance
        if lo > hi:
            lo = hi = (lo + hi) / 2.0
        if axis == "h":
            return (min(max(p[0], lo), hi), at)
        return (at, min(max(p[1], lo), hi))

    def energy(self, v, act, p):
        """Eq. (9), physical: straight length from p to the end point times the eq. (2) factor."""
        if act[0] == "W":
            return 0.0
        e = self.end_point(v, act, p)
        return math.sqrt((e[0] - p[0]) ** 2 + (e[1] - p[1]) ** 2) * self.factor[(v, act[1])]


def _tied(a, b):
    return abs(a - b) <= TIE * max(1.0, abs(a), abs(b))


def solve_stage(w, verts, pos, visited):
    """One stage: the canonical minimum of eq. (7) and the facts a test compares.

    Returns a dict: `actions` (per robot (op, target)), `cost` (None for a stall stage),
    `status` ("ok" | "stall" | "done" | "unreachable"), `paper_min` (min of I over the
    paper's literal action sets) and `game_min` (over the free-move rule's sets).
    """
    unexplored = w.goal - visited
    if not unexplored:
        return {"status": "done", "actions": [("W", v) for v in verts], "cost": None}
    if not any(math.isfinite(w.dmin(v, unexplored)) for v in verts):
        return {"status": "unreachable", "actions": [("W", v) for v in verts], "cost": None}
    literal, game = [], []
    for v, p in zip(verts, pos):
        here = w.dmin(v, unexplored)
        rows_l, rows_g = [], []
        for act in w.actions(v):
            x1 = v if act[0] == "W" else act[1]  # eq. (6)
            d = w.dmin(x1, unexplored)
            if not math.isfinite(d):
                continue  # I would be infinite
            e = w.energy(v, act, p)
            claim = x1 if x1 in unexplored else None
            opt = (act, e, d, claim)
            rows_l.append(opt)
            free = act[0] != "W" and round(e * 1e9) == 0  # I_E quantises to 0
            closer = d < here and not _tied(d, here)
            if free and claim is None and not closer:
                continue  # a free move that neither explores nor gets closer
            rows_g.append(opt)
        if not rows_l:
            raise ValueError("a robot from whose vertex no unexplored sector is reachable")
        literal.append(rows_l)
        game.append(rows_g)

    def cost(profile):
        """Eq. (7): -I_R + I_E + I_D, with R/k shared among the k robots entering one sector."""
        k = {}
        for _, _, _, c in profile:
            if c is not None:
                k[c] = k.get(c, 0) + 1
        i_r = sum(w.R / k[c] for _, _, _, c in profile if c is not None)
        return -i_r + sum(e for _, e, _, _ in profile) + sum(d for _, _, d, _ in profile)

    paper_min = min(cost(pr) for pr in itertools.product(*literal))
    scored = [(cost(pr), pr) for pr in itertools.product(*game)]  # lexicographic order
    best = min(c for c, _ in scored)
    tied = [pr for c, pr in scored if _tied(c, best)]
    fewest = min(sum(1 for o in pr if o[0][0] == "W") for pr in tied)
    choice = next(pr for pr in tied if sum(1 for o in pr if o[0][0] == "W") == fewest)
    out = {"paper_min": paper_min, "game_min": best}
    if all(o[0][0] == "W" for o in choice):
        out.update(status="stall", cost=None, actions=_stall_break(w, verts, unexplored))
    else:
        out.update(status="ok", cost=best, actions=[o[0] for o in choice])
    return out


def _stall_break(w, verts, unexplored):
    """The robot nearest (min-cost path) an unexplored goal sector, ties by robot, takes the
    first operator of that path (nearest sector by index, then the path by vertex order)."""
    ds = [w.dmin(v, unexplored) for v in verts]
    i = min((k for k in range(len(verts)) if math.isfinite(ds[k]) and ds[k] > 0),
            key=lambda k: (ds[k], k))
    v = verts[i]
    u = min(x for x in unexplored if _tied(w.dist[v, x], ds[i]))
    step = next(j for j in range(w.n) if math.isfinite(w.w[v, j])
                and _tied(w.w[v, j] + w.dist[j, u], w.dist[v, u]))
    act = next(a for a in w.actions(v) if a[1] == step and a[0] != "W")
    return [act if k == i else ("W", verts[k]) for k in range(len(verts))]


def _um(p):
    return (round(p[0] * 1_000_000) / 1_000_000, round(p[1] * 1_000_000) / 1_000_000)


def play(w, mode="sync", max_stages=500):
    """Explore the world to its end; a list of stage records and the run's status.

    sync: every chosen action completes within the stage. event: all robots drive their
    straight paths at the same speed; the stage ends when the first finishes (ties in
    nano-metres); the others replan from where they are.
    """
    verts = [r[1] for r in w.robots]
    pos = [r[2] for r in w.robots]
    visited = {r[1] for r in w.robots} & w.goal
    stages = []
    for n in range(1, max_stages + 1):
        pos = [_um(p) for p in pos]
        sol = solve_stage(w, verts, pos, visited)
        if sol["status"] in ("done", "unreachable"):
            return stages, "complete" if sol["status"] == "done" else "unreachable"
        acts = sol["actions"]
        ends = [w.end_point(v, a, p) for v, a, p in zip(verts, acts, pos)]
        lengths = [math.sqrt((e[0] - p[0]) ** 2 + (e[1] - p[1]) ** 2) for e, p in zip(ends, pos)]
        movers = [i for i, a in enumerate(acts) if a[0] != "W"]
        if mode == "sync":
            finishers = movers
        else:
            first = min(round(lengths[i] * 1e9) for i in movers)
            finishers = [i for i in movers if round(lengths[i] * 1e9) == first]
        rec = {"n": n, "vertices": [w.ids[v] for v in verts], "positions": list(pos),
               "actions": [w.label(v, a) for v, a in zip(verts, acts)],
               "cost": sol["cost"], "status": sol["status"],
               "paper_min": sol["paper_min"], "game_min": sol["game_min"],
               "finishers": [w.robots[i][0] for i in finishers]}
        dt = lengths[finishers[0]]
        for i in movers:
            if i in finishers:
                pos[i], verts[i] = ends[i], acts[i][1]
            else:
                f = dt / lengths[i]
                pos[i] = (pos[i][0] + (ends[i][0] - pos[i][0]) * f,
                          pos[i][1] + (ends[i][1] - pos[i][1]) * f)
        visited |= {verts[i] for i in finishers if verts[i] in w.goal}
        rec["visited"] = [w.ids[s] for s in sorted(visited)]
        stages.append(rec)
    return stages, "stage-cap"
