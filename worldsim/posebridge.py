"""The pose bridge: the team's worldsim role for real ROS 2 robots (`nashteam posebridge`).

The coordinator forms stages from worldsim's liveliness token and its `Pose`s; a team of
real robots has no worldsim. The bridge is that pose source: for every robot it
subscribes the robot's pose topic over rmw_zenoh (nav_msgs/Odometry or
geometry_msgs/PoseWithCovarianceStamped: `RosBodyConfig`, as the robot's agent reads it),
carries each pose into the world's frame (`map_to_world`), localises it on the world's
graph (`Model.localise`, worldsim's hysteresis) and publishes the team's `Pose`, tagged
as worldsim's. One client session per distinct `connect` list (each robot's own
rmw_zenohd); node `nashteam_posebridge` in each robot's namespace.

It holds worldsim's liveliness token (with its proof) and serves `world/state`: each
robot's newest pose, `entered` (every sector a robot was localised in), drops; it sees
no commands, so the state's epoch and stage are 0. A pose stamped s ns is of tick
floor(s * TICK_HZ / 1e9) (shared.wire.ros2.stamp_tick), the clock the agents' ROS bodies
number their scans by. A malformed ROS sample (bad CDR or attachment, a non-finite pose)
is dropped and counted (`ros:pose:<id>`), a pose in no sector (`off-map:<id>`) too.

No simulator here: it imports no pymunk. Every Zenoh entity hands its samples to one
inbox, drained by the loop.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from shared.core.model import Model
from shared.core.world import World
from shared.errors import UsageError
from shared.wire import keys, ros2
from shared.wire.auth import Keyring
from shared.wire.messages import DecodeError, DropCounter, Pose, encode
from shared.wire.ros2 import RosBodyConfig
from shared.wire.runtime import announce_ready, team_session
from shared.wire.transport import Inbox, ZenohArgs, check_endpoint, open_session

__all__ = ["BridgeConfig", "RobotPoses", "PoseBridge", "load_robots", "run_bridge", "NODE"]

ROLE = "worldsim"
NODE = "nashteam_posebridge"
_READERS = ("coordinator", "observer")
_QUERY = "query"  # the inbox tag of world/state queries (robots' samples: their ids)


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    """Whose poses the bridge carries and how it joins the team."""

    robots: tuple[tuple[int, RosBodyConfig], ...]  # (robot id, its ROS side), by id
    zenoh: ZenohArgs = ZenohArgs()
    keys: Keyring = field(default_factory=Keyring.none)  # the worldsim role's


def load_robots(path: str, world: World, n: int | None = None):
    """The ROS side of the world's first n robots (default all) from a JSON file mapping
    robot ids to RosBodyConfig fields; ValueError naming the file, the entry, the field
    and the fix."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror})") from None
    except ValueError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    ids = [r.id for r in world.robots]
    if not isinstance(d, dict):
        raise ValueError(f'{path}: write a JSON object of robot id -> ROS settings, e.g. '
                         f'{{"1": {{"namespace": "/robot1", '
                         f'"connect": ["tcp/192.168.1.11:7447"]}}}}')
    for k in d:
        if k not in {str(r) for r in ids}:
            raise ValueError(f'{path}: robot "{k}": world {world.name!r} has robots '
                             + ", ".join(map(str, ids)))
    out = []
    for r in ids[:n]:
        if str(r) not in d:
            raise ValueError(f'{path}: no entry for robot {r}; add "{r}": {{"namespace": '
                             f'"/robot{r}", "connect": [...]}} or serve fewer (--robots)')
        at = f'{path}: robot "{r}"'
        rc = RosBodyConfig.parse(d[str(r)], at)
        for ep in rc.connect:
            check_endpoint(ep, f"{at}: connect")
        out.append((r, rc))
    topics: dict[tuple, int] = {}
    for r, rc in out:
        k = (rc.connect, rc.domain, ros2.fq_name(rc.namespace, rc.pose_topic))
        if k in topics:
            raise ValueError(f"{path}: robots {topics[k]} and {r} read one topic, {k[2]}, on "
                             f"one router and domain; give each robot its own namespace")
        topics[k] = r
    return tuple(out)


class RobotPoses:
    """One robot's ROS poses carried into the team's: world frame, vertex, tick."""

    def __init__(self, rid: int, rc: RosBodyConfig, model: Model, drops: DropCounter):
        self.rid, self.tf, self.model, self.drops = rid, rc.map_to_world, model, drops
        self.ros_type = ros2.ODOMETRY if rc.pose_type == "odometry" else ros2.POSE_COV
        self.vertex: int | None = None
        self.pose: Pose | None = None  # the newest one published

    def take(self, sample) -> Pose | None:
        """The team's Pose of a ROS pose sample (None: dropped and counted)."""
        try:
            msg, _, _ = ros2.Node.take(sample, self.ros_type)
            x, y, th, st = ros2.planar_pose(msg)
            if not all(map(math.isfinite, (x, y, th))) or st < 0:
                raise DecodeError("a pose not finite, or stamped before 1970")
        except DecodeError:
            self.drops.drop(f"ros:pose:{self.rid}")
            return None
        x, y, th = ros2.to_world(x, y, th, self.tf)
        v = self.model.localise((x, y), self.vertex)
        if v is None:
            self.drops.drop(f"off-map:{self.rid}")
            return None
        self.vertex = v
        vel = omega = 0.0
        if self.ros_type == ros2.ODOMETRY:  # the base's own speeds (forward, yaw rate)
            tw = msg.twist.twist
            vel, omega = (float(a) if math.isfinite(a) else 0.0
                          for a in (tw.linear.x, tw.angular.z))
        self.pose = Pose(ROLE, self.rid, st / 1e9, ros2.stamp_tick(st), x, y, th,
                         self.model.ids[v], vel, omega)
        return self.pose


class PoseBridge:
    """Every robot's poses and what world/state says of them (no Zenoh)."""

    def __init__(self, world: World, robots, drops: DropCounter):
        self.world, self.drops = world, drops
        self.model = Model(world)
        self.robots = {r: RobotPoses(r, rc, self.model, drops) for r, rc in robots}
        # every sector a robot was localised in: what a restarted coordinator checks the
        # agents' visited sets against
        self.entered: set[str] = set()

    def take(self, rid: int, sample) -> Pose | None:
        rp = self.robots[rid]
        p = rp.take(sample)
        if p is not None and not self.model.is_door(rp.vertex):
            self.entered.add(p.vertex)
        return p

    def state(self) -> dict:
        """The world-state reply: worldsim's fields this bridge knows (no doors, no
        furniture; epoch and stage 0: it sees no commands)."""
        poses = [rp.pose for rp in self.robots.values() if rp.pose is not None]
        newest = max(poses, key=lambda p: p.tick, default=None)
        return {"world": self.world.name, "mode": "posebridge", "tick_hz": ros2.TICK_HZ,
                "t": newest.t if newest else 0.0, "tick": newest.tick if newest else 0,
                "epoch": 0, "stage": 0, "ended": "", "paused": False,
                "robots": [{"id": p.robot, "x": p.x, "y": p.y, "theta": p.theta,
                            "vertex": p.vertex, "vel": p.vel, "omega": p.omega, "t": p.t,
                            "tick": p.tick} for p in poses],
                "entered": sorted(self.entered), "drops": self.drops.snapshot()}


class _Process:
    """The bridge on Zenoh: the robots' ROS sessions in, the team's poses and state out."""

    def __init__(self, world: World, cfg: BridgeConfig, team, stack: contextlib.ExitStack):
        self.team, self.s, self.keys = cfg.zenoh.team, team, cfg.keys
        self.drops = DropCounter()
        self.core = PoseBridge(world, cfg.robots, self.drops)
        self.inbox = Inbox(drops=self.drops)  # bounded: a flood drops the oldest, counted
        bp = dict(encoding="application/msgpack", congestion_control=zenoh.CongestionControl.BLOCK)
        self.pubs = {r: team.declare_publisher(keys.pose(self.team, r), **bp)
                     for r, _ in cfg.robots}
        self._ents = [*self.pubs.values(), team.declare_queryable(
            keys.world_state(self.team), self.inbox.sink(_QUERY))]
        self.sessions = _ros_sessions(cfg, stack)
        ros2.warm()
        for k, (r, rc) in enumerate(cfg.robots):
            node = ros2.Node(self.sessions[rc.connect], rc.domain, rc.namespace, NODE,
                             rc.humble, node_id=k + 1)
            stack.callback(node.close)
            node.subscribe(rc.pose_topic, self.core.robots[r].ros_type, self.inbox.sink(str(r)))
        bare = keys.alive(self.team, ROLE)
        self._ents.append(team.liveliness().declare_token(
            keys.alive(self.team, ROLE, None, self.keys.token_proof(bare, ["coordinator"]))))

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.inbox.wait(0.05)
            for tag, sample in self.inbox.drain():
                if tag == _QUERY:
                    self._answer(sample)
                else:
                    self._publish(int(tag), sample)

    def _publish(self, rid: int, sample) -> None:
        p = self.core.take(rid, sample)
        if p is None:
            return
        msg = encode(p)
        self.pubs[rid].put(msg, attachment=self.keys.tag(keys.pose(self.team, rid), msg,
                                                        _READERS))

    def _answer(self, q) -> None:
        with q:
            k = keys.world_state(self.team)
            body = msgpack.packb(self.core.state(), use_bin_type=True)
            q.reply(k, body, encoding="application/msgpack",
                    attachment=self.keys.tag(k, body, _READERS))

    def close(self) -> None:
        for ent in reversed(self._ents):  # the token first
            with contextlib.suppress(Exception):
                ent.undeclare()


def _ros_sessions(cfg: BridgeConfig, stack: contextlib.ExitStack) -> dict:
    """One client session per distinct `connect` list: each robot's own router."""
    out = {}
    for r, rc in cfg.robots:
        if rc.connect in out:
            continue
        try:
            out[rc.connect] = stack.enter_context(open_session(ZenohArgs(
                team=cfg.zenoh.team, mode="client", connect=rc.connect,
                lease_ms=cfg.zenoh.lease_ms)))
        except UsageError as e:
            raise UsageError(f"robot {r}'s router {', '.join(rc.connect)}: {e}") from None
    return out


def run_bridge(world: World, cfg: BridgeConfig, stop: threading.Event) -> int:
    """Run the bridge until `stop` is set; return 0."""
    with team_session(cfg.zenoh, ROLE) as session, contextlib.ExitStack() as stack:
        proc = _Process(world, cfg, session, stack)
        try:
            announce_ready("posebridge", as_role=ROLE, team=cfg.zenoh.team, world=world.name,
                           robots=",".join(str(r) for r, _ in cfg.robots),
                           ros_sessions=len(proc.sessions), zid=str(session.zid()))
            proc.run(stop)
        finally:
            proc.close()
            print(f"DROPS posebridge {json.dumps(proc.drops.snapshot(), sort_keys=True)}",
                  flush=True)
    return 0
