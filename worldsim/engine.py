"""The simulation state worldsim publishes: physics, control ticks, localisation, commands.

Pure (no Zenoh, no wall clock): `sim.py` feeds it commands and controls and asks it to
advance one control tick; everything it does is a function of those calls, so a
lockstep run is reproducible. Simulated time is `tick / tick_hz`; each tick is
`physics_hz / tick_hz` physics steps.

Commands: a `Cmd` for robot r is accepted when it names r in its key and its body,
r exists, and its tick is not in the future (> the current tick) nor stale (in
lockstep: < the current tick; paced: older than r's last accepted cmd). A robot whose
last accepted command is older than `cmd_timeout` simulated seconds is braked to a
stop (its set-point becomes 0, ramped by the acceleration limits) and stays where it
is as an obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared.wire.messages import Cmd, DropCounter, Pose, Scan
from shared.core.model import Model
from shared.core.world import World
from worldsim.physics import PhysicsWorld

__all__ = ["EngineConfig", "Engine", "SENDER"]

SENDER = "worldsim"


@dataclass(frozen=True, slots=True)
class EngineConfig:
    """What the simulation is: world, seed, robots, rates and sensor model."""

    seed: int = 0
    robots: int | None = None  # the first N of the world's robots (more: extra robots)
    doors: tuple[tuple[str, bool], ...] = ()  # overrides of the drawn door states
    physics_hz: int = 100
    tick_hz: int = 20
    cmd_timeout: float = 0.5  # simulated seconds
    sensor_range: float = 4.0
    noise: float = 0.0
    lockstep: bool = True


@dataclass(slots=True)
class _RobotState:
    rid: int
    vertex: int | None
    last_cmd_t: float = -math.inf
    last_cmd_tick: int = -1
    cmds: int = 0
    braking: bool = True


@dataclass(slots=True)
class Engine:
    """Control ticks over a `PhysicsWorld`, with localisation and command bookkeeping."""

    world: World
    cfg: EngineConfig
    drops: DropCounter = field(default_factory=DropCounter)
    physics: PhysicsWorld = field(init=False)
    model: Model = field(init=False)
    tick: int = 0
    epoch_stage: tuple[int, int] = (0, 0)
    answered: set = field(default_factory=set)
    robots: dict = field(default_factory=dict)
    substeps: int = field(init=False)
    ended: str = ""  # the run's end status once the coordinator's End was seen (latched)
    ended_at: tuple[int, int] = (0, 0)  # its (epoch, stage): a cmd of a later stage unlatches
    # every sector a robot was localised in since this simulation began: the evidence a
    # restarted coordinator checks the agents' visited sets against
    entered: set = field(default_factory=set)

    def __post_init__(self) -> None:
        c = self.cfg
        if c.physics_hz % c.tick_hz:
            raise ValueError("physics_hz must be a multiple of tick_hz")
        self.substeps = c.physics_hz // c.tick_hz
        self.physics = PhysicsWorld(self.world, seed=c.seed, doors=dict(c.doors),
                                    dt=1.0 / c.physics_hz, sensor_range=c.sensor_range,
                                    noise=c.noise)
        self.model = Model(self.world)
        self._place_robots()

    def _place_robots(self) -> None:
        """The first N world robots at their starts (or the free spot nearest), then extras.

        Extra robots (N beyond the world's) get the next ids and go near the sector
        centres in sector order.
        """
        w, pw = self.world, self.physics
        starts = list(w.robots)
        n = len(starts) if self.cfg.robots is None else self.cfg.robots
        todo = [(rs.id, rs.position, w.sector(rs.sector)) for rs in starts[:n]]
        next_id = max((r.id for r in starts), default=0) + 1
        for k in range(max(0, n - len(starts))):
            s = w.sectors[k % len(w.sectors)]
            todo.append((next_id + k, s.centre, s))
        for rid, p, sector in todo:
            x, y = pw.free_spot(p[0], p[1], sector)
            pw.add_robot(rid, x, y, 0.0)
            self.robots[rid] = _RobotState(rid, self.model.localise((x, y)))
            self._enter(self.robots[rid].vertex)

    def _enter(self, v: int | None) -> None:
        if v is not None and not self.model.is_door(v):
            self.entered.add(self.model.ids[v])

    # ---- clock ----------------------------------------------------------------

    @property
    def tick_dt(self) -> float:
        return 1.0 / self.cfg.tick_hz

    @property
    def t(self) -> float:
        """Simulated time of the current tick, seconds."""
        return self.tick / self.cfg.tick_hz

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return tuple(self.robots)

    # ---- commands -------------------------------------------------------------

    def accept(self, key_robot: int | None, cmd: Cmd) -> str | None:
        """Apply cmd, or return why it is dropped (the caller counts the reason)."""
        if key_robot is None or key_robot != cmd.robot:
            return "cmd:wrong-robot"
        st = self.robots.get(cmd.robot)
        if st is None:
            return "cmd:unknown-robot"
        if cmd.tick > self.tick:
            return "cmd:future"
        if (cmd.tick < self.tick) if self.cfg.lockstep else (cmd.tick < st.last_cmd_tick):
            return "cmd:stale"
        self.physics.command(cmd.robot, cmd.vel, cmd.omega)
        st.last_cmd_t = self.t
        st.last_cmd_tick = cmd.tick
        st.cmds += 1
        st.braking = False
        if cmd.tick == self.tick:
            self.answered.add(cmd.robot)
        es = (cmd.epoch, cmd.stage)
        if es > self.epoch_stage:
            self.epoch_stage = es
        if self.ended and es > self.ended_at:  # a new run on the same world
            self.ended = ""
        return None

    def waiting_for(self, live: set[int]) -> set[int]:
        """The live robots that have not answered the current tick yet."""
        return {r for r in live if r in self.robots} - self.answered

    # ---- advancing ------------------------------------------------------------

    def advance(self) -> None:
        """Simulate one control tick: brake timed-out robots, step physics, localise."""
        now = self.t
        pw = self.physics
        for st in self.robots.values():
            if not st.braking and now - st.last_cmd_t >= self.cfg.cmd_timeout - 1e-9:
                st.braking = True
            if st.braking:
                pw.command(st.rid, 0.0, 0.0)
        for _ in range(self.substeps):
            pw.step()
        self.tick += 1
        self.answered = set()
        for st in self.robots.values():
            x, y, _ = pw.pose(st.rid)
            v = self.model.localise((x, y), st.vertex)
            if v is not None:
                st.vertex = v
                self._enter(v)
        return None

    # ---- doors ------------------------------------------------------------------

    def set_door(self, door_id: str, open: bool) -> bool:
        """Open or close a door; whether it changed. KeyError for an unknown door."""
        return self.physics.set_door(door_id, open)

    # ---- messages ---------------------------------------------------------------

    def vertex_id(self, rid: int) -> str:
        v = self.robots[rid].vertex
        return "" if v is None else self.model.ids[v]

    def pose_msg(self, rid: int) -> Pose:
        x, y, th = self.physics.pose(rid)
        vel, om = self.physics.velocity(rid)
        return Pose(sender=SENDER, robot=rid, t=self.t, tick=self.tick, x=x, y=y, theta=th,
                    vertex=self.vertex_id(rid), vel=vel, omega=om)

    def scan_msg(self, rid: int) -> Scan:
        x, y, th = self.physics.pose(rid)
        e, s = self.epoch_stage
        return Scan(sender=SENDER, robot=rid, t=self.t, tick=self.tick,
                    ranges=self.physics.ranges(rid), x=x, y=y, theta=th,
                    vertex=self.vertex_id(rid), epoch=e, stage=s, ended=self.ended)

    def state(self, live: set[int] | None = None) -> dict:
        """The whole world state as plain data (the world-state queryable's reply)."""
        robots = []
        for rid, st in self.robots.items():
            x, y, th = self.physics.pose(rid)
            vel, om = self.physics.velocity(rid)
            robots.append({"id": rid, "x": x, "y": y, "theta": th, "vertex": self.vertex_id(rid),
                           "vel": vel, "omega": om, "cmd_tick": st.last_cmd_tick,
                           "cmds": st.cmds, "braking": st.braking,
                           "live": live is not None and rid in live})
        e, s = self.epoch_stage
        return {"world": self.world.name, "seed": self.cfg.seed, "t": self.t, "tick": self.tick,
                "tick_hz": self.cfg.tick_hz, "physics_hz": self.cfg.physics_hz,
                "epoch": e, "stage": s, "ended": self.ended, "robots": robots, "doors": self.physics.doors,
                "boxes": [list(b) for b in self.physics.boxes],
                "entered": sorted(self.entered), "drops": self.drops.snapshot()}
