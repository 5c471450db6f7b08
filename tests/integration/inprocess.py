"""The whole team in one process without Zenoh: the real worldsim engine, the real
coordinator state machine and the real agents, their messages passed as encoded bytes.

`worldsim.engine.Engine` (lockstep), `coordinator.state.CoordinatorState` and
`agent.node.Agent` (given a session whose publishers only collect what is put) are the
objects the processes run; only the transport is replaced, by a fixed order per control
tick, the one lockstep gives:

1. worldsim's poses of tick T go to the coordinator (stages it forms go to every agent);
2. each robot's scan of tick T goes to its agent, in id order; an agent that reports an
   event withholds its command, the coordinator restages on the event, every agent gets
   the stage, and the withheld scan is answered with a stop (as the agent process does);
3. the commands of tick T are given to the engine (`Engine.accept`), which then advances.

Statuses go to the coordinator (its digest checks); the run ends on its `End`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agent.node import Agent, AgentConfig
from coordinator.state import CoordinatorState, NewStage, RunEnd
from shared.core.world import World
from shared.tools.report import sequences
from shared.wire import keys
from shared.wire.messages import Cmd, Event, Stage, Status, decode, encode
from shared.wire.transport import ZenohArgs
from worldsim.engine import Engine, EngineConfig

__all__ = ["TeamRun", "run_team"]


class _Pub:
    def __init__(self, key: str, outbox: list):
        self.key, self.outbox = key, outbox
        self.key_expr = key  # what the agent tags its puts with (shared.wire.auth)

    def put(self, payload: bytes, **_kw) -> None:
        self.outbox.append((self.key, bytes(payload)))

    def undeclare(self) -> None:
        pass


class _Session:
    """What `Agent` needs of a Zenoh session: publishers whose puts are collected."""

    def __init__(self):
        self.outbox: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str, **_kw) -> _Pub:
        return _Pub(key, self.outbox)


@dataclass
class TeamRun:
    """What an in-process run did."""

    robots: tuple[int, ...]
    stages: list[NewStage] = field(default_factory=list)
    statuses: list[dict] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    vertices: dict[int, list[str]] = field(default_factory=dict)
    trace: dict[int, list[tuple[int, float, float]]] = field(default_factory=dict)
    status: str = ""
    ticks: int = 0
    visited: tuple[str, ...] = ()
    disagreements: list = field(default_factory=list)
    drops: dict = field(default_factory=dict)

    @property
    def time(self) -> float:
        return self.ticks / 20.0

    @property
    def failures(self) -> list[Event]:
        return [e for e in self.events if e.event == "failed"]

    def sequences(self) -> dict[int, list[str]]:
        """Each robot's operators, an action carried on over several stages counted once."""
        return sequences(self.statuses, list(self.robots))


def run_team(world: World, *, seed: int = 0, noise: float = 0.0, theta: float = 0.0,
             max_ticks: int = 2400, team: str = "inprocess") -> TeamRun:
    """Explore `world` with all its robots until the coordinator ends the run (or
    `max_ticks` control ticks pass: status "timeout")."""
    eng = Engine(world, EngineConfig(seed=seed, noise=noise, lockstep=True))
    for rid in eng.robot_ids:  # the heading every robot starts with (the engine places them at 0)
        r = eng.physics._robots[rid]
        r.body.angle = r.control.angle = theta
    ids = tuple(sorted(eng.robot_ids))
    coord = CoordinatorState(world, team, robots=len(ids))
    sessions = {r: _Session() for r in ids}
    agents = {r: Agent(AgentConfig(r, ZenohArgs(team=team), verbose=False), world, sessions[r])
              for r in ids}
    run = TeamRun(ids, vertices={r: [eng.vertex_id(r)] for r in ids},
                  trace={r: [] for r in ids})

    def deliver(outputs) -> bool:
        """Coordinator outputs to the agents; False once the run has ended."""
        for o in outputs:
            if isinstance(o, NewStage):
                run.stages.append(o)
                si = o.input
                msg = encode(Stage(sender="coordinator", epoch=si.epoch, stage=si.stage,
                                   reason=o.reason, input=si.encode(), tick=o.tick))
                for r in ids:
                    agents[r].handle_stage(msg)
                    drain(r)
            elif isinstance(o, RunEnd):
                run.status = o.end.status
                for r in ids:
                    agents[r].handle_end(encode(o.end))
                return False
        return True

    cmds: dict[int, Cmd] = {}
    live = [True]

    def drain(r: int) -> None:
        """Agent r's outbox: statuses and events to the coordinator, commands kept."""
        box = sessions[r].outbox
        while box:
            key, payload = box.pop(0)
            if key == keys.cmd(team, r):
                c = decode(payload, Cmd)
                if not c.hold:  # a hold is no answer (this loop answers the scan itself)
                    cmds[r] = c
            elif key == keys.status(team, r):
                st = decode(payload, Status)
                run.statuses.append({"robot": st.robot, "epoch": st.epoch, "stage": st.stage,
                                     "action": st.action, "input": st.input_digest,
                                     "mode": st.mode})
                if live[0]:
                    live[0] = deliver(coord.on_status(st, eng.t, key_robot=r))
            elif key == keys.event(team, r):
                ev = decode(payload, Event)
                run.events.append(ev)
                if live[0]:
                    live[0] = deliver(coord.on_event(ev, eng.t, key_robot=r))

    for r in ids:
        drain(r)
        coord.on_join(str(r), 0.0)
    live[0] = deliver(coord.on_worldsim(True, 0.0))
    while live[0] and eng.tick < max_ticks:
        for r in ids:
            if live[0]:
                live[0] = deliver(coord.on_pose(eng.pose_msg(r), eng.t, key_robot=r))
        if not live[0]:
            break
        cmds.clear()
        for r in ids:
            scan = eng.scan_msg(r)
            run.trace[r].append((scan.tick, scan.x, scan.y))
            answered = agents[r].handle_scan(scan)
            drain(r)
            if not answered:
                agents[r].answer_stopped(scan)
                drain(r)
        for r, c in sorted(cmds.items()):
            why = eng.accept(r, c)
            if why is not None:
                raise AssertionError(f"robot {r}'s command for tick {c.tick} dropped: {why}")
        eng.advance()
        for r in ids:
            v = eng.vertex_id(r)
            if v != run.vertices[r][-1]:
                run.vertices[r].append(v)
    if not run.status:
        run.status = "timeout"
    run.ticks = eng.tick
    run.visited = coord.visited_ordered
    run.disagreements = list(coord.disagreements)
    run.drops = {"coordinator": dict(coord.drops),
                 **{f"agent-{r}": agents[r].drops.snapshot() for r in ids},
                 "worldsim": eng.drops.snapshot()}
    return run
