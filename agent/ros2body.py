"""A ROS 2 robot as the agent's body, over rmw_zenoh (shared.wire.ros2; docs/ros2.md).

Two Zenoh sessions: the team's (as for every agent) and the ROS one, a client of the
robot's router (`rmw_zenohd`, or worldsim --ros2). The body is node `nashteam_agent`
in the robot's namespace: it subscribes the LaserScan (any number of rays, folded onto
the 8 rangers) and the pose (nav_msgs/Odometry or PoseWithCovarianceStamped, carried
from the map frame into the world's by `map_to_world`), and publishes cmd_vel Twists,
clamped to the configured limits.

Real robots run on wall time: every LaserScan (once a pose is known) is a scan, its tick
that of its stamp on the team's clock (`next_tick`: shared.wire.ros2.stamp_tick, which
the pose bridge numbers the robot's poses by), strictly increasing.
Against worldsim --ros2 (`sim_clock`) a scan is the LaserScan and pose stamped t, its
tick t times the Clock's rate, its stage the Clock's; the Twist answering it carries t
as its attachment timestamp, after an Ack when the agent acts under a newer stage, so
the lockstep run is the same every time (docs/ros2.md, "Pacing").

Safety: a zero Twist on close (exit, stop), while the team's coordinator is gone, on a
stale stage (the agent stops the robot), and for a scan whose pose is outside the map.
A killed agent sends nothing: only the robot's own cmd_vel timeout stops it then.
"""

from __future__ import annotations

import math

from shared.wire import ros2
from shared.wire.messages import Ack, Clock, DecodeError, Scan, decode, encode
from shared.wire.transport import ZenohArgs, open_session

__all__ = ["Ros2Body", "fold_rays", "clamp", "next_tick"]

N_RANGERS = 8


def fold_rays(ranges, angle_min: float, increment: float, range_min: float,
              range_max: float, cap: float, offset: float = 0.0,
              window: float = 0.0) -> tuple[float, ...]:
    """8 rangers (bearing k*45 deg, counter-clockwise from the heading) from any scan:
    each the nearest valid ray within `window` of its bearing (always the ray nearest
    its bearing); invalid rays (NaN, inf, outside [range_min, range_max]) read `cap`."""
    ranges = ranges.tolist() if hasattr(ranges, "tolist") else [float(r) for r in ranges]
    n = len(ranges)
    if n == N_RANGERS and angle_min == 0.0 and window == 0.0 and offset == 0.0 and \
            abs(increment - 2.0 * math.pi / N_RANGERS) < 1e-6:  # one ray a ranger (worldsim)
        return tuple(min(r, cap) if math.isfinite(r) and range_min <= r <= range_max
                     else cap for r in ranges)
    out = []
    for k in range(N_RANGERS):
        bearing = k * 2.0 * math.pi / N_RANGERS
        best = cap
        if n and increment != 0.0:
            lo = math.ceil((bearing - window - angle_min) / increment - 1e-9)
            hi = math.floor((bearing + window - angle_min) / increment + 1e-9)
            near = round((bearing - angle_min) / increment)
            idx = set(range(lo, hi + 1)) | {near}
            for i in idx:
                j = i % n if abs(increment * n - 2 * math.pi) < 1e-3 else i
                if 0 <= j < n:
                    r = ranges[j]
                    if math.isfinite(r) and range_min <= r <= range_max:
                        best = min(best, max(0.0, r - offset))
        out.append(min(best, cap))
    return tuple(out)


def next_tick(prev: int, stamp_ns: int) -> int | None:
    """The tick of a wall-time LaserScan stamped `stamp_ns`, the scan before it being of
    tick `prev`: its stamp's tick; prev + 1 for a second scan in one tick (ticks strictly
    increase); None for a third (no scan: a scanner faster than TICK_HZ is answered at
    TICK_HZ, so an event's tick stays within one of the poses' clock). A stamp more than
    a tick back is a clock that went back (a restarted simulator): its own tick."""
    t = ros2.stamp_tick(stamp_ns)
    if t == prev:
        return prev + 1
    return None if t == prev - 1 else t


def clamp(vel: float, omega: float, max_linear: float, max_angular: float):
    """The command within the limits (a NaN is a stop)."""
    if not (math.isfinite(vel) and math.isfinite(omega)):
        return 0.0, 0.0
    return max(-max_linear, min(max_linear, vel)), max(-max_angular, min(max_angular, omega))


class Ros2Body:
    """The agent's body on a ROS 2 robot (see the module doc)."""

    def __init__(self, cfg, model, team_session, drops):
        """`team_session` is not used: even the sim clock rides on the robot's session."""
        self.cfg, self.rc, self.model, self.drops = cfg, cfg.ros, model, drops
        self.kinds = ("ros", "ros-scan", "ros-pose", "clock")
        self.s = open_session(ZenohArgs(team=cfg.zenoh.team, mode="client",
                                        connect=tuple(self.rc.connect),
                                        lease_ms=cfg.zenoh.lease_ms))
        ros2.warm()
        self.node = ros2.Node(self.s, self.rc.domain, self.rc.namespace, self.rc.node,
                              self.rc.humble)
        self.pose_type = ros2.ODOMETRY if self.rc.pose_type == "odometry" else ros2.POSE_COV
        self.cmd_pub = self.node.publisher(self.rc.cmd_topic, ros2.TWIST)
        self.ack_pub = self.s.declare_publisher(
            ros2.sim_key(self.rc.domain, self.node.namespace, "ack"), express=True)
        self.scan_msg = None  # (stamp ns, 8 ranges)
        self.pose = None  # (stamp ns, x, y, theta) in the world's frame
        self.clock: Clock | None = None
        self.emitted = -1  # the stamp of the last sim-clock scan
        self.vertex: int | None = None
        self.tick = -1  # the tick of the last wall-time scan
        self.last_tick = 0  # the tick of the last command
        self.team_alive = True

    def declare(self, inbox) -> None:
        rc, node = self.rc, self.node
        clock = ros2.sim_key(rc.domain, node.namespace, "clock")
        self.by_key = {node.key(rc.scan_topic, ros2.LASER_SCAN): "ros-scan",
                       node.key(rc.pose_topic, self.pose_type): "ros-pose", clock: "clock"}
        ns = f"{rc.domain}/{node.namespace.strip('/')}/"
        if rc.sim_clock and node.namespace != "/" and all(k.startswith(ns) for k in self.by_key):
            # worldsim's namespaces hold just scan, odom, cmd_vel and the pacing keys: one
            # subscriber, so the Clock keeps its place before its tick's scan (a real
            # robot's namespace carries images and more: one subscriber a topic there)
            import zenoh

            node.announce(rc.scan_topic, ros2.LASER_SCAN)
            node.announce(rc.pose_topic, self.pose_type)
            # a tick is the Clock (when it changed), the LaserScan, then the pose, in
            # that order: only the pose completes a scan, so only it wakes the loop
            pose_key = node.key(rc.pose_topic, self.pose_type)
            self.s.declare_subscriber(ns + "**", inbox.sink(
                "ros", quiet=lambda s: str(s.key_expr) != pose_key),
                allowed_origin=zenoh.Locality.REMOTE)
            return
        node.subscribe(rc.scan_topic, ros2.LASER_SCAN, inbox.sink("ros-scan"))
        node.subscribe(rc.pose_topic, self.pose_type, inbox.sink("ros-pose"))
        if rc.sim_clock:
            self.s.declare_subscriber(clock, inbox.sink("clock"))

    def take(self, kind: str, sample) -> Scan | None:
        if kind == "ros":
            kind = self.by_key.get(str(sample.key_expr), "")
            if not kind:
                return None  # another topic of the namespace (someone's cmd_vel)
        try:
            if kind == "clock":
                self._take_clock(sample)
            elif kind == "ros-pose":
                msg, _, _ = self.node.take(sample, self.pose_type)
                x, y, th, st = ros2.planar_pose(msg)
                self.pose = (st, *ros2.to_world(x, y, th, self.rc.map_to_world))
            else:
                msg, _, _ = self.node.take(sample, ros2.LASER_SCAN)
                rc = self.rc
                self.scan_msg = (ros2.stamp_ns(msg.header.stamp), fold_rays(
                    msg.ranges, msg.angle_min, msg.angle_increment, msg.range_min,
                    msg.range_max, rc.range_cap, rc.range_offset, rc.ray_window))
                if not rc.sim_clock:
                    return self._scan_now()
        except DecodeError:
            self.drops.drop(f"ros:{kind}")
            return None
        return self._scan_sim() if self.rc.sim_clock else None

    def _take_clock(self, sample) -> None:
        if not self.cfg.keys.check(sample, "worldsim"):
            raise DecodeError("clock not from worldsim")
        c = decode(sample.payload.to_bytes(), Clock)
        if c.sender != "worldsim":
            raise DecodeError("clock not from worldsim")
        self.clock = c

    def _scan_now(self) -> Scan | None:
        """Wall-time pacing: a LaserScan is the scan of its stamp's tick, with the newest pose."""
        st = self.scan_msg[0]
        tick = next_tick(self.tick, st)
        if self.pose is None or tick is None:
            return None
        self.tick = tick
        return self._scan(tick, st / 1e9, self.scan_msg[1], self.pose[1:])

    def _scan_sim(self) -> Scan | None:
        """Sim-clock pacing: the LaserScan and pose of one stamp, once both are in, under
        the newest Clock (sent before its tick's sensors)."""
        c, sc, p = self.clock, self.scan_msg, self.pose
        if c is None or sc is None or p is None or sc[0] != p[0] or sc[0] == self.emitted:
            return None
        self.emitted = sc[0]
        tick = round(sc[0] * c.hz / 1e9)
        return self._scan(tick, sc[0] / 1e9, sc[1], p[1:], c.epoch, c.stage, c.ended)

    def _scan(self, tick, t, ranges, pose, epoch=0, stage=0, ended="") -> Scan:
        x, y, th = pose
        self.vertex = self.model.localise((x, y), self.vertex)
        vid = "" if self.vertex is None else self.model.ids[self.vertex]
        return Scan("worldsim", self.cfg.robot, t, tick, ranges, x, y, th, vid, epoch, stage,
                    ended)

    def command(self, tick: int, vel: float, omega: float, epoch: int, stage: int) -> None:
        if not self.team_alive:
            vel = omega = 0.0
        v, w = clamp(vel, omega, self.rc.max_linear, self.rc.max_angular)
        c = self.clock if self.rc.sim_clock else None
        self.last_tick = tick
        if c is None:
            self.cmd_pub.put(ros2.twist(v, w))
            return
        if (epoch, stage) > (c.epoch, c.stage):  # news for the world: say so first
            payload = encode(Ack(str(self.cfg.robot), self.cfg.robot, tick,
                                 self.cmd_pub.seq + 1, epoch, stage))
            self.ack_pub.put(payload, attachment=self.cfg.keys.tag(
                str(self.ack_pub.key_expr), payload, ("worldsim",)))
        self.cmd_pub.put(ros2.twist(v, w), ts_ns=round(tick * 1e9 / c.hz))

    def hold(self, tick: int, epoch: int, stage: int) -> None:
        return None  # a ROS robot's world does not wait on holds (no `Held`: docs/protocol.md)

    def _stop(self) -> None:
        """A zero Twist (on the sim clock: stamped as the answer to the last tick, as the
        worldsim body's stop is a Cmd for it, so the simulator takes it)."""
        c = self.clock if self.rc.sim_clock else None
        ts = None if c is None else round(self.last_tick * 1e9 / c.hz)
        self.cmd_pub.put(ros2.twist(0.0, 0.0), ts_ns=ts)

    def team(self, alive: bool) -> None:
        self.team_alive = alive
        if not alive:
            self._stop()

    def close(self) -> None:
        try:
            self._stop()
        finally:
            self.node.close()
            self.s.close()
