"""A seeded office generator: corridors with rooms on both sides, as `World` values.

Layout (metres, y up). An office is a stack of `blocks`; each block is a row of south
rooms, a corridor 2 m wide split into corridor parts (one per room column, linked
sector-to-sector, traversed by GoTo) and a row of north rooms. Every room has a door onto
its corridor part; some rooms have a second door to the next room of their row. A west
spine (a vertical corridor split into one part per block) joins the corridors of all
blocks; offices of several blocks get an east spine too, so the corridors form loops.
Some doors are rarely open (low open probability), rooms carry random clutter, and the
goal is every sector.

`generate_layout` draws worlds of other shapes, for trying the team beyond corridor
offices: `grid` (rooms in rows and columns, doors between neighbours, no corridor; a random
spanning tree of doors keeps every room reachable, more doors make loops), `chain` (rooms
in one row, each door into the next near alternate ends of the wall: one path, zigzag
drives), `comb` (rooms between two parallel corridors, with a door onto one or both;
a spine joins the corridors at the west end, and at the east end too past 6 rooms) and
`hall` (an open hall of linked parts two deep, rooms along both its long sides).

Everything random comes from one `random.Random(seed)`: the same arguments give the
same world, on every machine. `to_json` writes the world-file format that
`shared.core.worldfile.parse_world` reads.
"""

from __future__ import annotations

import math
import random
from typing import Any

from shared.core.world import Door, Params, Point, RobotStart, Sector, World
from shared.core.worldfile import MAX_METRES

__all__ = ["generate", "generate_layout", "LAYOUTS", "to_json", "rooms_for_vertices",
           "vertex_count"]

_ROOM_W = 4.0  # room (and corridor part) width along the corridor
_ROOM_H = 3.0  # room depth
_CORR_H = 2.0  # corridor width (the default)
_MAX_CORRIDOR = 10.0
_SPINE_W = 2.0  # spine (cross corridor) width
_GRID_ROOM = 4.0  # grid: square rooms
_CHAIN_H = 5.0  # chain: room depth (north-south); widths are drawn
_COMB_DEPTH = 5.0  # comb: room depth between the two corridors
_COMB_W = 3.5  # comb: room (and corridor part) width
_HALL_PART = 3.0  # hall: square hall parts, and the rooms' width and depth


def generate(rooms: int, seed: int, robots: int = 3, *, columns: int | None = None,
             same_sector: bool = False, second_door: float = 0.3, low_open: float = 0.1,
             clutter: float = 0.8, symmetric: bool = False, door_radius: float = 0.5,
             a: float = 3.0, reward: float = 20.0, robot_diameter: float = 0.55,
             name: str | None = None, back_door: float = 0.0,
             corridor: float = _CORR_H) -> World:
    """A random office with `rooms` rooms and `robots` robots, fixed by `seed`.

    Parameters
    ----------
    rooms: number of rooms (>= 1); corridors, spines and doors follow from it.
    robots: number of robots (ids 1..robots). They start at the centres of distinct
        sectors (rooms and corridor parts in random order; once every sector holds one,
        further robots share sectors on a grid of robot-sized cells), or all in one room
        when `same_sector` (robots beyond its capacity fill the nearest sectors).
    columns: room columns per corridor side; by default at most 12, so large offices get
        several parallel corridors joined by the spines.
    second_door: probability that a room has a door to its east neighbour in its row.
    low_open: probability that a door's open probability is low (0.2 or 0.3).
    clutter: room clutter is drawn from {0, 0.1, ..., clutter}; corridors have none.
    back_door: probability that a north room has a door into the south room of the next
        corridor block behind it (rooms with three doors, shortcuts between corridors).
    corridor: the corridors' width (m; the spines stay 2 m), at least two door radii: the
        doors of the rooms on both sides may face each other.
    symmetric: a mirror-symmetric office (north rooms mirror south rooms about each
        corridor's axis; one clutter value, doors at the rooms' middles, no second doors,
        every door open), which makes many exact cost ties.
    """
    if rooms < 1:
        raise ValueError("an office needs at least one room")
    if robots < 0:
        raise ValueError("the number of robots cannot be negative")
    if not 2 * door_radius <= corridor <= _MAX_CORRIDOR:
        raise ValueError(f"a corridor of {corridor:g} m: give {2 * door_radius:g} to "
                         f"{_MAX_CORRIDOR:g} m (two door radii: doors may face each other)")
    rng = random.Random(seed)
    cols = columns or min(12, max(1, math.ceil(rooms / 2)))
    blocks = math.ceil(rooms / (2 * cols))
    width = _SPINE_W + cols * _ROOM_W + (_SPINE_W if blocks > 1 else 0.0)
    office = _Office(rng, symmetric=symmetric, low_open=low_open, clutter=clutter,
                     door_radius=door_radius, corridor=corridor)
    office.add_blocks(rooms, cols, blocks, width, second_door)
    if back_door > 0.0 and not symmetric:
        office.add_back_doors(back_door)
    sectors, doors, links = office.sectors, office.doors, office.links
    starts = _place(rng, sectors, doors, links, robots, same_sector, robot_diameter)
    params = Params(a=a, reward=reward, robot_diameter=robot_diameter, portal_clearance=0.5)
    return World(name=name or f"office-{rooms}r-s{seed}", width=width,
                 height=blocks * office.block_h,
                 sectors=tuple(sectors), doors=tuple(doors), links=tuple(links),
                 robots=tuple(starts), goal=tuple(s.id for s in sectors), params=params,
                 description=f"generated office: {rooms} rooms, {blocks} corridor(s) of "
                             f"{cols} parts, seed {seed}")


LAYOUTS = ("office", "grid", "chain", "comb", "hall")


def generate_layout(layout: str, rooms: int, seed: int, robots: int = 3, *,
                    same_sector: bool = False, low_open: float = 0.1, clutter: float = 0.8,
                    door_radius: float = 0.5, a: float = 3.0, reward: float = 20.0,
                    robot_diameter: float = 0.55, name: str | None = None,
                    back_door: float = 0.0, corridor: float = _CORR_H) -> World:
    """A random world of one of the `LAYOUTS` with `rooms` rooms, fixed by `seed`.

    `office` is `generate` (the only layout `back_door` and `corridor` apply to). The others draw
    doors, open probabilities and clutter as offices do and place robots the same way.
    """
    if layout == "office":
        return generate(rooms, seed, robots, same_sector=same_sector, low_open=low_open,
                        clutter=clutter, door_radius=door_radius, a=a, reward=reward,
                        robot_diameter=robot_diameter, name=name, back_door=back_door,
                        corridor=corridor)
    if layout not in _SHAPES:
        raise ValueError(f"unknown layout {layout!r}; use one of {', '.join(LAYOUTS)}")
    if rooms < 1:
        raise ValueError("a world needs at least one room")
    if robots < 0:
        raise ValueError("the number of robots cannot be negative")
    rng = random.Random(seed)
    b = _Office(rng, symmetric=False, low_open=low_open, clutter=clutter,
                door_radius=door_radius)
    width, height, what = _SHAPES[layout](b, rooms)
    if max(width, height) > MAX_METRES:
        raise ValueError(f"a {layout} of {rooms} rooms is {max(width, height):g} m long, beyond "
                         f"the world format's {MAX_METRES:g} m; give fewer rooms")
    starts = _place(rng, b.sectors, b.doors, b.links, robots, same_sector, robot_diameter)
    params = Params(a=a, reward=reward, robot_diameter=robot_diameter, portal_clearance=0.5)
    return World(name=name or f"{layout}-{rooms}r-s{seed}", width=width, height=height,
                 sectors=tuple(b.sectors), doors=tuple(b.doors), links=tuple(b.links),
                 robots=tuple(starts), goal=tuple(s.id for s in b.sectors), params=params,
                 description=f"generated {layout}: {what}, seed {seed}")


def _grid(b: _Office, rooms: int) -> tuple[float, float, str]:
    cols = math.ceil(math.sqrt(rooms))
    rows = math.ceil(rooms / cols)
    g = _GRID_ROOM
    cell = {}
    for k in range(rooms):  # row by row from the south-west; the last row may be short
        i, j = k % cols, k // cols
        cell[i, j] = b._sector("room", (i * g, j * g, (i + 1) * g, (j + 1) * g),
                               b._draw_clutter())
    walls = [(c, n) for c in cell for n in ((c[0] + 1, c[1]), (c[0], c[1] + 1)) if n in cell]
    b.rng.shuffle(walls)
    group = {c: c for c in cell}  # union-find over rooms: the first doors form a tree

    def root(c):
        while group[c] != c:
            group[c] = group[group[c]]
            c = group[c]
        return c

    for c, n in walls:
        joins = root(c) != root(n)
        if joins:
            group[root(c)] = root(n)
        if joins or b.rng.random() < 0.4:
            (i, j), east = c, n[0] != c[0]
            centre = (Point((i + 1) * g, b._along(j * g, (j + 1) * g)) if east
                      else Point(b._along(i * g, (i + 1) * g), (j + 1) * g))
            b._door(cell[c], cell[n], centre)
    return cols * g, rows * g, f"{rooms} rooms in {rows} rows of {cols}"


def _chain_rooms(b: _Office, rooms: int) -> tuple[float, float, str]:
    x, prev = 0.0, None
    for k in range(rooms):
        w = b.rng.choice((3.0, 3.5, 4.0, 4.5))
        room = b._sector("room", (x, 0.0, x + w, _CHAIN_H), b._draw_clutter())
        if prev is not None:  # near the south end of the wall, then the north, in turn
            off = b.rng.choice((0.8, 1.0, 1.2))
            b._door(prev, room, Point(x, off if k % 2 else _CHAIN_H - off))
        prev, x = room, x + w
    return x, _CHAIN_H, f"{rooms} rooms in a row"


def _comb(b: _Office, rooms: int) -> tuple[float, float, str]:
    east = rooms > 6
    top = _CORR_H + _COMB_DEPTH
    width = _SPINE_W + rooms * _COMB_W + (_SPINE_W if east else 0.0)
    west = b._sector("corridor", (0.0, 0.0, _SPINE_W, top + _CORR_H), 0.0)
    xs = [_SPINE_W + k * _COMB_W for k in range(rooms + 1)]
    south = [b._sector("corridor", (xs[k], 0.0, xs[k + 1], _CORR_H), 0.0) for k in range(rooms)]
    north = [b._sector("corridor", (xs[k], top, xs[k + 1], top + _CORR_H), 0.0)
             for k in range(rooms)]
    b.links += [(west.id, south[0].id), (west.id, north[0].id)] + _chain(south) + _chain(north)
    if east:
        spine = b._sector("corridor", (width - _SPINE_W, 0.0, width, top + _CORR_H), 0.0)
        b.links += [(south[-1].id, spine.id), (north[-1].id, spine.id)]
    for k in range(rooms):
        room = b._sector("room", (xs[k], _CORR_H, xs[k + 1], top), b._draw_clutter())
        to_south = b.rng.random() < 0.75
        if to_south:
            b._door(room, south[k], Point(b._along(xs[k], xs[k + 1]), _CORR_H))
        if not to_south or b.rng.random() < 0.5:
            b._door(room, north[k], Point(b._along(xs[k], xs[k + 1]), top))
    return width, top + _CORR_H, (f"{rooms} rooms between two corridors"
                                  f"{' joined at both ends' if east else ''}")


def _hall(b: _Office, rooms: int) -> tuple[float, float, str]:
    h = _HALL_PART
    cols = max(2, math.ceil(rooms / 2))
    parts = [[b._sector("corridor", (i * h, h + j * h, (i + 1) * h, h + (j + 1) * h), 0.0)
              for i in range(cols)] for j in range(2)]
    for j in range(2):
        b.links += _chain(parts[j])
    b.links += [(parts[0][i].id, parts[1][i].id) for i in range(cols)]
    n_south = math.ceil(rooms / 2)
    for side, count in (("south", n_south), ("north", rooms - n_south)):
        row = []
        for i in range(count):
            y0, wall, part = ((0.0, h, parts[0][i]) if side == "south"
                              else (3 * h, 3 * h, parts[1][i]))
            room = b._sector("room", (i * h, y0, (i + 1) * h, y0 + h), b._draw_clutter())
            b._door(room, part, Point(b._along(i * h, (i + 1) * h), wall))
            row.append(room)
        b._second_doors(row, 0.3)
    return cols * h, 4 * h, f"{rooms} rooms along a hall of {2 * cols} linked parts"


class _Office:
    """An office being built: sectors, doors and links in file order, all drawn from one rng."""

    def __init__(self, rng: random.Random, *, symmetric: bool, low_open: float, clutter: float,
                 door_radius: float, corridor: float = _CORR_H):
        self.rng = rng
        self.corridor = corridor  # office corridors' width
        self.block_h = 2 * _ROOM_H + corridor  # a corridor block: rooms, corridor, rooms
        self.symmetric = symmetric
        self.low_open = low_open
        self.clutter = clutter
        self.door_radius = door_radius
        self.sectors: list[Sector] = []
        self.doors: list[Door] = []
        self.links: list[tuple[str, str]] = []
        self.south_rows: list[list[Sector | None]] = []  # one per block, None past the last room
        self.north_rows: list[list[Sector | None]] = []
        self._sym_clutter = self._draw_clutter() if symmetric else 0.0

    def add_blocks(self, rooms: int, cols: int, blocks: int, width: float,
                   second_door: float) -> None:
        """The corridor blocks south to north with their rooms, and the spines joining them."""
        spine_w: list[Sector] = []
        spine_e: list[Sector] = []
        for b in range(blocks):
            west, parts, east = self._corridor(b, cols, width, blocks > 1)
            spine_w.append(west)
            if east is not None:
                spine_e.append(east)
            for i, side in enumerate(("south", "north")):
                # rooms fill the rows in order, south then north of each block
                present = min(cols, max(0, rooms - (2 * b + i) * cols))
                row = self._rooms(b, side, parts, present)
                (self.south_rows if side == "south" else self.north_rows).append(row)
                if not self.symmetric:
                    self._second_doors(row, second_door)
        self.links += _chain(spine_w) + _chain(spine_e)

    def add_back_doors(self, p: float) -> None:
        """With probability p, a door from each north room into the room behind it, next block."""
        for north, south in zip(self.north_rows, self.south_rows[1:]):
            for a, b in zip(north, south):
                if a is None or b is None or self.rng.random() >= p:
                    continue
                self._door(a, b, Point(self._along(a.xmin, a.xmax), a.ymax))

    def _corridor(self, b: int, cols: int, width: float,
                  east: bool) -> tuple[Sector, list[Sector], Sector | None]:
        """Block b's west spine part, corridor parts and east spine part, linked in a row."""
        yb = b * self.block_h
        yc = yb + _ROOM_H
        west = self._sector("corridor", (0.0, yb, _SPINE_W, yb + self.block_h), 0.0)
        parts = [self._sector("corridor", (_SPINE_W + k * _ROOM_W, yc,
                                           _SPINE_W + (k + 1) * _ROOM_W, yc + self.corridor), 0.0)
                 for k in range(cols)]
        self.links += [(west.id, parts[0].id)] + _chain(parts)
        if not east:
            return west, parts, None
        spine = self._sector("corridor", (width - _SPINE_W, yb, width, yb + self.block_h), 0.0)
        self.links.append((parts[-1].id, spine.id))
        return west, parts, spine

    def _rooms(self, b: int, side: str, parts: list[Sector],
               present: int) -> list[Sector | None]:
        """Block b's first `present` rooms on one side, each with a door onto its corridor part."""
        yb = b * self.block_h
        yc = yb + _ROOM_H  # the corridor's south wall
        wall_y = yc if side == "south" else yc + self.corridor
        row: list[Sector | None] = []
        for k, part in enumerate(parts):
            if k >= present:
                row.append(None)
                continue
            xa, xb = _SPINE_W + k * _ROOM_W, _SPINE_W + (k + 1) * _ROOM_W
            rect = ((xa, yb, xb, yc) if side == "south"
                    else (xa, yc + self.corridor, xb, yb + self.block_h))
            c = self._sym_clutter if self.symmetric else self._draw_clutter()
            room = self._sector("room", rect, c)
            row.append(room)
            self._door(room, part, Point(self._along(xa, xb), wall_y))
        return row

    def _second_doors(self, row: list[Sector | None], p: float) -> None:
        """With probability p, a door from each room of the row to its east neighbour."""
        r = self.door_radius
        for left, right in zip(row, row[1:]):
            if left is None or right is None or self.rng.random() >= p:
                continue
            # on the shared vertical wall, clear of its ends (0.1 m grid)
            lo, hi = left.ymin + r + 0.1, left.ymax - r - 0.1
            y = lo + self.rng.randint(0, max(0, int(round((hi - lo) * 10)))) / 10.0
            self._door(left, right, Point(left.xmax, round(y, 6)))

    def _sector(self, kind: str, rect: tuple[float, float, float, float], c: float) -> Sector:
        n = len(self.sectors) + 1
        s = Sector(f"s{n}", f"{'R' if kind == 'room' else 'C'}{n}", kind, *rect, c)
        self.sectors.append(s)
        return s

    def _door(self, a: Sector, b: Sector, centre: Point) -> None:
        if self.symmetric:
            o = 1.0
        elif self.rng.random() < self.low_open:
            o = self.rng.choice((0.2, 0.3))
        else:
            o = self.rng.choice((1.0, 1.0, 1.0, 0.9))
        k = len(self.doors) + 1
        self.doors.append(Door(f"d{k}", f"D{k}", centre.x, centre.y, self.door_radius, o,
                               (a.id, b.id)))

    def _along(self, lo: float, hi: float) -> float:
        """A door centre on a wall [lo, hi], at least 1.2 m from its ends (0.1 m grid)."""
        if self.symmetric:
            return (lo + hi) / 2.0
        n = int(round((hi - lo - 2.4) * 10))
        return round(lo + 1.2 + self.rng.randint(0, max(0, n)) / 10.0, 6)

    def _draw_clutter(self) -> float:
        """A clutter coefficient from {0, 0.1, ..., clutter}."""
        return round(self.rng.randint(0, int(round(self.clutter * 10))) / 10, 1)


_SHAPES = {"grid": _grid, "chain": _chain_rooms, "comb": _comb, "hall": _hall}


def _chain(sectors: list[Sector]) -> list[tuple[str, str]]:
    """Links joining each sector to the next."""
    return [(p.id, q.id) for p, q in zip(sectors, sectors[1:])]


def _place(rng: random.Random, sectors: list[Sector], doors: list[Door],
           links: list[tuple[str, str]], n: int, same: bool, diameter: float) -> list[RobotStart]:
    if n == 0:
        return []
    if same:
        # fill one room, then the sectors nearest to it (breadth first over doors and links)
        first = rng.choice([s for s in sectors if s.kind == "room"])
        nbr: dict[str, list[str]] = {s.id: [] for s in sectors}
        for x, y in [d.sectors for d in doors] + list(links):
            nbr[x].append(y)
            nbr[y].append(x)
        by_id = {s.id: s for s in sectors}
        order, seen = [first], {first.id}
        for s in order:
            for t in sorted(set(nbr[s.id]) - seen, key=[x.id for x in sectors].index):
                seen.add(t)
                order.append(by_id[t])
        order += [s for s in sectors if s.id not in seen]
        slots = [(s, p) for s in order for p in _slots(s, doors, diameter)]
        if n > len(slots):
            raise ValueError(f"{n} robots do not fit in the world")
        return [RobotStart(i + 1, s.id, p) for i, (s, p) in enumerate(slots[:n])]
    order = list(sectors)
    rng.shuffle(order)
    used: dict[str, list[Point]] = {}
    out = []
    for i in range(n):
        k = i % len(order)
        s = order[k]
        if s.id not in used:
            used[s.id] = _slots(s, doors, diameter)
        if not used[s.id]:  # the sector is full: use the next one with room to spare
            s = next((t for t in order[k + 1:] + order[:k]
                      if used.setdefault(t.id, _slots(t, doors, diameter))), None)
            if s is None:
                raise ValueError(f"{n} robots do not fit in the world")
        out.append(RobotStart(i + 1, s.id, used[s.id].pop(0)))
    return out


def _slots(s: Sector, doors: list[Door], diameter: float) -> list[Point]:
    """Start points in s, the centre first: a grid of robot-sized cells clear of doors."""
    step = diameter + 0.05
    c = s.centre
    rad = diameter / 2 + 0.01
    kx = int((s.xmax - s.xmin) / 2 / step) + 1
    ky = int((s.ymax - s.ymin) / 2 / step) + 1
    near = [d for d in doors if s.id in d.sectors]
    pts = []
    for i in range(-kx, kx + 1):
        for j in range(-ky, ky + 1):
            p = Point(round(c.x + i * step, 6), round(c.y + j * step, 6))
            if not s.contains(p, -rad):
                continue
            if any(math.hypot(p.x - d.cx, p.y - d.cy) <= d.radius + rad for d in near):
                continue
            pts.append((i * i + j * j, i, j, p))
    return [p for *_, p in sorted(pts)]


def vertex_count(world: World) -> int:
    """Sectors plus doors: the number of vertices of the world's graph."""
    return len(world.sectors) + len(world.doors)


def rooms_for_vertices(vertices: int) -> int:
    """About how many rooms give an office of `vertices` vertices (default options)."""
    # per room: the room, its corridor door, its corridor part (1/2), 0.3 second doors;
    # plus a spine part or two per corridor
    return max(1, round(vertices / 2.83))


def to_json(world: World) -> dict[str, Any]:
    """The world as a world-file document (format nashteam-world, version 1)."""
    p = world.params
    radius = {d.radius for d in world.doors}
    door_radius = radius.pop() if len(radius) == 1 else 0.5
    all_goal = tuple(world.goal) == tuple(s.id for s in world.sectors)
    doc: dict[str, Any] = {
        "format": "nashteam-world",
        "version": 1,
        "name": world.name,
        "description": world.description,
        "workspace": {"width": world.width, "height": world.height},
        "parameters": {"a": p.a, "R": p.reward, "door_radius": door_radius,
                       "robot_diameter": p.robot_diameter, "portal_clearance": p.portal_clearance},
        "sectors": [{"id": s.id, "name": s.name, "kind": s.kind,
                     "rect": [s.xmin, s.ymin, s.xmax, s.ymax], "clutter": s.clutter}
                    for s in world.sectors],
        "doors": [{"id": d.id, "name": d.name, "centre": [d.cx, d.cy], "radius": d.radius,
                   "open_probability": d.open_probability, "sectors": list(d.sectors)}
                  for d in world.doors],
        "links": [list(ln) for ln in world.links],
        "robots": [{"id": rb.id, "start": rb.sector, "position": [rb.position.x, rb.position.y]}
                   for rb in world.robots],
        "goal": "all" if all_goal else list(world.goal),
    }
    return doc
