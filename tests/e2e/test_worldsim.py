"""The worldsim process end to end: spawned for real, driven by an in-test agent peer.

Each test starts `nashteam worldsim` on loopback (a port from `free_ports`, multicast
off) under a `Supervisor`, joins it with a peer session that declares the agent's
liveliness token, subscribes to its robot's scans and answers each scan's tick with a
Cmd, and asserts on scans, poses, door states and the world-state queryable.
"""

from __future__ import annotations

import math
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import msgpack
import pytest
import zenoh
from zenoh.handlers import FifoChannel, RingChannel

from shared.wire import keys
from shared.wire.messages import Cmd, Control, DoorState, Pose, Scan, decode, encode
from shared.wire.supervise import Child, Supervisor, free_ports, python_cmd
from shared.wire.transport import ZenohArgs, open_session
from shared.core.worldfile import load_world
from tests.waiting import holds_for, wait_until
from worldsim.physics import PhysicsWorld

WORLD = "tiny"  # r1 | r2 rooms over a corridor c1 - c2; robot 2 starts in r2 at (6.5, 4.5)
pytestmark = pytest.mark.timeout(60)


@dataclass
class Sim:
    child: Child
    session: zenoh.Session
    team: str

    def state(self, timeout: float = 5.0) -> dict:
        for reply in self.session.get(keys.world_state(self.team), timeout=timeout):
            if reply.ok is not None:
                return msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
        raise TimeoutError("no world-state reply")

    def control(self, verb: str, **kw) -> None:
        self.session.put(keys.control(self.team, verb), encode(Control(sender="test", verb=verb, **kw)))


@contextmanager
def worldsim(*flags: str, world: str = WORLD):
    port = free_ports(1)[0]
    ep = f"tcp/127.0.0.1:{port}"
    team = f"t{port}"
    with Supervisor() as sup:
        child = sup.start("worldsim", python_cmd("worldsim", "--world", world, "--team", team,
                                                 "--listen", ep, *flags))
        child.wait_ready(30)
        with open_session(ZenohArgs(team=team, connect=(ep,))) as s:
            yield Sim(child, s, team)
        assert child.stop(grace=5) == 0


@dataclass
class Agent:
    """An in-test agent for robot `rid`: answers every scan with `policy(scan)`."""

    sim: Sim
    rid: int
    scans: list = field(default_factory=list)

    def __post_init__(self):
        s, team = self.sim.session, self.sim.team
        self.sub = s.declare_subscriber(keys.scan(team, self.rid), RingChannel(64))
        self.pub = s.declare_publisher(keys.cmd(team, self.rid))
        self.token = s.liveliness().declare_token(keys.alive(team, "agent", self.rid))

    def close(self):
        self.token.undeclare()
        self.sub.undeclare()
        self.pub.undeclare()

    def joined(self, timeout: float = 10.0) -> int:
        """Wait until worldsim counts this agent live; the tick it waits at."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.sim.state()
            if self.rid in st["live"]:
                return st["tick"]
            time.sleep(0.02)
        raise TimeoutError("worldsim never saw the agent")

    def run(self, policy, until, timeout: float = 30.0, start_tick: int = 0) -> Scan:
        """Answer each new scan with policy(scan) until until(scan) holds; that scan.

        policy returns (vel, omega) or (vel, omega, epoch, stage).
        """
        deadline = time.monotonic() + timeout
        last = -1
        while time.monotonic() < deadline:
            smp = self.sub.try_recv()
            if smp is None:
                time.sleep(0.0002)
                continue
            scan = decode(smp.payload.to_bytes(), Scan)
            if scan.tick <= last or scan.tick < start_tick:
                continue
            last = scan.tick
            self.scans.append(scan)
            v, w, *es = policy(scan)
            epoch, stage = es or (0, 0)
            self.pub.put(encode(Cmd(sender=str(self.rid), robot=self.rid, tick=scan.tick,
                                    vel=v, omega=w, epoch=epoch, stage=stage)))
            if until(scan):
                return scan
        raise TimeoutError(f"robot {self.rid}: condition not met; last scan "
                           f"{self.scans[-1] if self.scans else None}")


def route(*points, vmax=0.5):
    """A waypoint-following policy (drives each leg straight, turning on the spot)."""
    todo = list(points)

    def policy(scan: Scan):
        while todo:
            tx, ty = todo[0]
            dist = math.hypot(tx - scan.x, ty - scan.y)
            if dist > 0.05 or len(todo) == 1:
                break
            todo.pop(0)
        if not todo:
            return 0.0, 0.0
        tx, ty = todo[0]
        dist = math.hypot(tx - scan.x, ty - scan.y)
        err = math.remainder(math.atan2(ty - scan.y, tx - scan.x) - scan.theta, math.tau)
        if dist < 0.03:
            return 0.0, 0.0
        v = min(vmax, dist) * max(0.0, math.cos(err)) ** 8
        return v, max(-2.0, min(2.0, 4.0 * err))

    return policy


def stalled(agent: Agent, ticks: int = 20, eps: float = 1e-4):
    """An `until`: the robot has not moved for `ticks` ticks (after moving at all)."""

    def until(scan: Scan) -> bool:
        sc = agent.scans
        if len(sc) <= ticks or math.dist((sc[0].x, sc[0].y), (scan.x, scan.y)) < 0.1:
            return False
        return all(math.dist((p.x, p.y), (scan.x, scan.y)) < eps for p in sc[-ticks:])

    return until


def vertices(scans) -> list[str]:
    out = []
    for s in scans:
        if not out or out[-1] != s.vertex:
            out.append(s.vertex)
    return out


# ---- tests --------------------------------------------------------------------

def test_ranges_match_the_geometry_and_a_forward_robot_stops_at_the_wall():
    world = load_world(WORLD)
    with worldsim() as sim:
        a = Agent(sim, 2)
        a.joined()
        first = a.run(lambda s: (0.5, 0.0), until=lambda s: True)
        ref = PhysicsWorld(world, seed=0)
        ref.add_robot(2, first.x, first.y, first.theta)
        assert first.ranges == pytest.approx(ref.ranges(2), abs=1e-6)
        r = world.params.robot_diameter / 2
        assert (first.x, first.y, first.theta) == pytest.approx((6.5, 4.5, 0.0))
        assert first.ranges[0] == pytest.approx(8.0 - 6.5 - r, abs=0.01)  # east wall
        assert first.ranges[2] == pytest.approx(6.0 - 4.5 - r, abs=0.01)  # north wall
        assert first.ranges[4] == pytest.approx(6.5 - 4.0 - r, abs=0.01)  # west wall
        t0 = first.tick
        end = a.run(lambda s: (0.5, 0.0), until=lambda s: s.tick >= t0 + 100)
        assert end.x == pytest.approx(8.0 - r, abs=0.01)
        assert end.ranges[0] < 0.01
        a.close()


def test_robot_passes_an_open_door_and_localises_sector_door_sector():
    with worldsim() as sim:
        doors = sim.state()["doors"]
        assert doors["d2-4"] is True  # seed 0 draws it open (o = 0.5)
        a = Agent(sim, 2)
        a.joined()
        a.run(route((6.0, 3.2), (6.0, 1.0)), until=lambda s: s.y < 1.1 and s.vertex == "c2")
        assert vertices(a.scans) == ["r2", "d2-4", "c2"]
        a.close()


def test_closed_door_blocks_until_opened_by_a_control_at_run_time():
    with worldsim("--door", "d2-4=closed") as sim:
        doors = sim.session.declare_subscriber(keys.all_doors(sim.team), FifoChannel(64))
        a = Agent(sim, 2)
        a.joined()
        pol = route((6.0, 3.2), (6.0, 1.0))
        blocked = a.run(pol, until=stalled(a))
        assert blocked.y == pytest.approx(2.0 + 0.275, abs=0.02)
        assert "c2" not in vertices(a.scans)
        sim.control("door", door="d2-4", open=True)
        deadline = time.monotonic() + 5
        seen = []
        while time.monotonic() < deadline and not any(d.door == "d2-4" and d.open for d in seen):
            smp = doors.try_recv()
            if smp is None:
                a.run(pol, until=lambda s: True, timeout=1)
                continue
            seen.append(decode(smp.payload.to_bytes(), DoorState))
        assert any(d.door == "d2-4" and d.open for d in seen)
        a.run(pol, until=lambda s: s.vertex == "c2" and s.y < 1.1)
        assert vertices(a.scans)[-2:] == ["d2-4", "c2"]
        doors.undeclare()
        a.close()


def _door_states(sub) -> list:
    out = []
    while (smp := sub.try_recv()) is not None:
        out.append(decode(smp.payload.to_bytes(), DoorState))
    return out


def test_door_closed_by_a_control_at_run_time_blocks_and_is_published():
    with worldsim() as sim:
        doors = sim.session.declare_subscriber(keys.all_doors(sim.team), FifoChannel(64))
        a = Agent(sim, 2)
        # worldsim publishes every door to a joining agent: once one arrives here, our
        # subscription is in place at worldsim (re-join until it is, within a deadline)
        seen: list = []

        def subscribed():
            seen.extend(_door_states(doors))
            if any(d.door == "d2-4" and d.open for d in seen):
                return True
            a.token.undeclare()
            time.sleep(0.05)
            a.token = sim.session.liveliness().declare_token(keys.alive(sim.team, "agent", 2))
            return False

        wait_until(subscribed, 10, "the doors published to a joining agent", interval=0.3)
        sim.control("door", door="d2-4", open=False)

        def closed():
            seen.extend(_door_states(doors))
            return [d for d in seen if (d.door, d.open) == ("d2-4", False)]

        assert wait_until(closed, 10, "DoorState d2-4 closed")
        assert sim.state()["doors"]["d2-4"] is False
        a.joined()
        a.run(route((6.0, 3.2), (6.0, 1.0)), until=stalled(a))
        assert a.scans[-1].y > 2.2
        assert "c2" not in vertices(a.scans)
        doors.undeclare()
        a.close()


def test_robot_whose_commands_stop_brakes_to_a_stop():
    with worldsim("--grace-ms", "20", "--cmd-timeout", "0.5") as sim:
        a = Agent(sim, 2)
        a.joined()
        t0 = a.run(lambda s: (0.0, 0.0), until=lambda s: True).tick
        a.run(lambda s: (0.3, 0.0), until=lambda s: s.tick >= t0 + 20)
        moving = next(r for r in sim.state()["robots"] if r["id"] == 2)
        assert moving["vel"] > 0.25 and not moving["braking"]
        # the agent hangs: alive but silent. worldsim waits the grace, then brakes.
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            st = sim.state()
            r2 = next(r for r in st["robots"] if r["id"] == 2)
            if st["t"] > moving["cmd_tick"] / 20 + 1.5:
                break
            time.sleep(0.05)
        assert r2["braking"] and abs(r2["vel"]) < 1e-3
        assert r2["x"] < 6.5 + 0.3 * (1.5 + 0.5) + 0.1  # coasted at most the timeout
        assert st["late"].get("2", 0) > 0
        later = next(r for r in sim.state()["robots"] if r["id"] == 2)
        assert later["x"] == pytest.approx(r2["x"], abs=1e-6)
        a.close()


def _scripted_trace(seed: str) -> list[tuple]:
    with worldsim("--seed", seed, "--grace-ms", "5000") as sim:
        a = Agent(sim, 2)
        t0 = a.joined()

        def script(s: Scan):
            k = s.tick - t0
            return 0.4 + 0.2 * math.sin(k / 7.0), 1.5 * math.sin(k / 11.0)

        a.run(script, until=lambda s: s.tick >= t0 + 120, start_tick=t0)
        a.close()
        return [(s.tick - t0, s.x, s.y, s.theta, s.ranges, s.vertex) for s in a.scans]


def test_lockstep_runs_with_the_same_seed_and_script_are_identical():
    one, two = _scripted_trace("4"), _scripted_trace("4")
    assert len(one) == 121
    assert one == two
    assert math.dist(one[0][1:3], one[-1][1:3]) > 0.3  # it really moved


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signal_within_2_s(sig):
    port = free_ports(1)[0]
    with Supervisor() as sup:
        child = sup.start("worldsim", python_cmd("worldsim", "--world", WORLD, "--team", f"t{port}",
                                                 "--listen", f"tcp/127.0.0.1:{port}"))
        child.wait_ready(30)
        time.sleep(0.3)  # let it simulate (no agents: as fast as it can)
        t = time.monotonic()
        child.signal(sig)
        rc = child.proc.wait(timeout=5)
        assert time.monotonic() - t < 2.0
        assert rc == 0


def test_malformed_and_foreign_cmds_are_dropped_and_counted():
    with worldsim() as sim:
        s, team = sim.session, sim.team
        a = Agent(sim, 2)
        a.joined()
        s.put(keys.cmd(team, 2), b"\xc1 not msgpack")
        s.put(keys.cmd(team, 2), msgpack.packb({"v": 1, "kind": "cmd", "sender": "2"}))
        s.put(keys.cmd(team, 2), encode(Cmd(sender="1", robot=1, tick=0, vel=1.0, omega=0.0)))
        s.put(keys.cmd(team, 9), encode(Cmd(sender="9", robot=9, tick=0, vel=1.0, omega=0.0)))
        s.put(keys.cmd(team, 2), msgpack.packb({"v": 1, "kind": "cmd", "sender": "1", "robot": 2,
                                                "tick": 0, "vel": 1.0, "omega": 0.0}))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            drops = sim.state()["drops"]
            if sum(drops.values()) >= 5:
                break
            time.sleep(0.05)
        assert drops.get("cmd:malformed") == 3
        assert drops.get("cmd:wrong-robot") == 1
        assert drops.get("cmd:unknown-robot") == 1
        assert sim.child.alive()
        r2 = next(r for r in sim.state()["robots"] if r["id"] == 2)
        assert r2["vel"] == pytest.approx(0.0, abs=1e-9)  # none of them moved it
        a.run(lambda s: (0.3, 0.0), until=lambda s: s.x > 6.6)  # still serving
        a.close()


def test_poses_carry_vertex_and_velocity_and_scans_the_agents_stage():
    with worldsim() as sim:
        poses = sim.session.declare_subscriber(keys.pose(sim.team, 2), RingChannel(8))
        a = Agent(sim, 2)
        t0 = a.joined()

        def policy(s: Scan):
            return (0.3, 0.0, 2, 5) if s.tick >= t0 + 20 else (0.3, 0.0)

        scan = a.run(policy, until=lambda s: s.tick >= t0 + 20)
        assert (scan.epoch, scan.stage) == (0, 0)
        nxt = a.run(policy, until=lambda s: s.tick > scan.tick)
        assert (nxt.epoch, nxt.stage) == (2, 5)
        p = None
        while (smp := poses.try_recv()) is not None:
            p = decode(smp.payload.to_bytes(), Pose)
        assert p is not None and p.vertex == "r2" and p.vel == pytest.approx(0.3, abs=0.02)
        poses.undeclare()
        a.close()


def test_pause_holds_the_clock_and_resume_restarts_it():
    with worldsim("--idle-rtf", "0") as sim:
        running = sim.state()["tick"]
        wait_until(lambda: sim.state()["tick"] > running, 10, "the clock running before the pause")

        def paused():
            if sim.state()["paused"]:
                return True
            sim.control("pause")  # idempotent; repeated until worldsim has it
            return False

        wait_until(paused, 10, "worldsim paused", interval=0.1)
        a = sim.state()["tick"]
        # unpaused with no agents it runs as fast as it can (thousands of ticks a second)
        holds_for(lambda: sim.state()["tick"] == a, 0.3, "the paused clock stands still")
        sim.control("resume")
        st = wait_until(lambda: (lambda s: s if not s["paused"] and s["tick"] > a else None)(
            sim.state()), 10, "the clock running again after resume")
        assert st["tick"] > a
