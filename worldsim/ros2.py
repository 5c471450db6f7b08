"""worldsim's robots as ROS 2 robots over rmw_zenoh (`nashteam worldsim --ros2`).

Robot r is node `worldsim` in namespace /robot<r>: it publishes `scan`
(sensor_msgs/LaserScan: the 8 rangers, bearing 0 = heading, counter-clockwise, read from
the robot's rim) and `odom` (nav_msgs/Odometry, frame `map`, which is the world's frame)
each tick, stamped with the simulated time, and obeys `cmd_vel` (geometry_msgs/Twist).
Node `worldsim_clock` publishes `/clock` (rosgraph_msgs/Clock) every tick for ROS tools
on sim time. The ROS session is a router (the robots' rmw_zenohd) that ROS tools and the
agents' ROS sessions join as clients.

Pacing (docs/ros2.md): after the ROS messages of tick T, the team's `Clock` (tick, t, and
the stage the cmds announced) goes to the agents; an agent answers with its Twist and an
`Ack` naming the Twist's sequence number, and the Twist so acknowledged is the robot's
command for tick T, so a lockstep run is the same every time. A robot without a live
agent, and any robot in a paced run (--rtf), obeys every Twist at once (teleop, ros2
topic pub, an agent on wall time).
"""

from __future__ import annotations

import contextlib

from zenoh.handlers import FifoChannel

from shared.wire import keys, ros2
from shared.wire.auth import agent_role
from shared.wire.messages import Ack, Clock, Cmd, DecodeError, decode, encode

__all__ = ["RosRobots", "namespace"]

_KEEP = 64  # twists remembered per robot for their acks


def namespace(rid: int) -> str:
    return f"/robot{rid}"


class RosRobots:
    """The engine's robots on a ROS session; `drain` feeds acknowledged Twists to it."""

    def __init__(self, proc, session, domain: int = 0, humble: bool = False):
        self.p, self.eng, self.s = proc, proc.engine, session
        self.nodes, self.scan_pub, self.odom_pub, self.by_key = {}, {}, {}, {}
        for i, rid in enumerate(self.eng.robot_ids):
            n = ros2.Node(session, domain, namespace(rid), "worldsim", humble, node_id=i + 1)
            self.nodes[rid] = n
            self.scan_pub[rid] = n.publisher("scan", ros2.LASER_SCAN)
            self.odom_pub[rid] = n.publisher("odom", ros2.ODOMETRY)
            n.announce("cmd_vel", ros2.TWIST)
            self.by_key[n.key("cmd_vel", ros2.TWIST)] = rid
        # every robot's cmd_vel through one subscriber: one channel to poll, not one a robot
        self.cmd_sub = session.declare_subscriber(ros2.data_key(
            domain, "/*/cmd_vel", ros2.TWIST, humble), FifoChannel(4096))
        self.clock_node = ros2.Node(session, domain, "/", "worldsim_clock", humble, node_id=0)
        self.clock_pub = self.clock_node.publisher("/clock", ros2.CLOCK)
        team = proc.team
        self.team_clock = proc.s.declare_publisher(keys.clock(team), express=True)
        self.acks = proc.s.declare_subscriber(keys.all_acks(team), FifoChannel(1024))
        self.readers = tuple(agent_role(r) for r in self.eng.robot_ids)
        self.twists: dict[int, dict[int, tuple[float, float]]] = {r: {} for r in self.nodes}
        self.pending: dict[int, list[Ack]] = {r: [] for r in self.nodes}

    # ---- out --------------------------------------------------------------------

    def publish_robot(self, rid: int) -> None:
        eng = self.eng
        x, y, th = eng.physics.pose(rid)
        vel, om = eng.physics.velocity(rid)
        t, rng = eng.t, eng.physics.ranges(rid)
        self.scan_pub[rid].put(ros2.laser_scan(t, f"robot{rid}/base_scan", rng,
                                               eng.cfg.sensor_range, scan_time=eng.tick_dt))
        self.odom_pub[rid].put(ros2.odometry(t, "map", f"robot{rid}/base_link", x, y, th,
                                             vel, om))

    def publish_clock(self) -> None:
        """/clock for ROS tools and the team's Clock for the agents (after the sensors)."""
        eng = self.eng
        self.clock_pub.put(ros2.clock(eng.t))
        e, s = eng.epoch_stage
        msg = encode(Clock("worldsim", eng.tick, eng.t, e, s, eng.ended))
        self.team_clock.put(msg, attachment=self.p.keys.tag(keys.clock(self.p.team), msg,
                                                            self.readers))

    # ---- in ---------------------------------------------------------------------

    def drain(self) -> None:
        """Take every Twist and Ack; apply the acknowledged Twists (or, for a robot with
        no live agent, any Twist at once)."""
        eng = self.eng
        by_ack = eng.cfg.lockstep  # paced: every Twist is obeyed at once, acks are moot
        while (s := self.cmd_sub.try_recv()) is not None:
            rid = self.by_key.get(str(s.key_expr))
            if rid is None:
                continue  # another namespace's cmd_vel: not one of our robots
            try:
                msg, seq, _ = ros2.Node.take(s, ros2.TWIST)
            except DecodeError:
                eng.drops.drop("ros:cmd_vel")
                continue
            vw = (float(msg.linear.x), float(msg.angular.z))
            if not by_ack or rid not in self.p.live:
                self._apply(Cmd(str(rid), rid, eng.tick, *vw))
                continue
            tw = self.twists[rid]
            tw[seq] = vw
            while len(tw) > _KEEP:
                tw.pop(next(iter(tw)))
        while (s := self.acks.try_recv()) is not None:
            self._take_ack(s)
        for rid, acks in self.pending.items():
            if not by_ack:
                acks.clear()
            while acks and acks[0].seq in self.twists[rid]:
                a = acks.pop(0)
                v, w = self.twists[rid].pop(a.seq)
                self._apply(Cmd(str(rid), rid, a.tick, v, w, a.epoch, a.stage))

    def _take_ack(self, s) -> None:
        r = keys.parse_robot(str(s.key_expr))
        if r is None or r not in self.pending or not self.p.keys.check(s, agent_role(r)):
            self.eng.drops.drop("ack:auth")
            return
        try:
            a = decode(s.payload.to_bytes(), Ack)
            if a.robot != r:
                raise DecodeError("ack for another robot")
        except DecodeError:
            self.eng.drops.drop("ack:malformed")
            return
        self.pending[r].append(a)

    def _apply(self, cmd: Cmd) -> None:
        why = self.eng.accept(cmd.robot, cmd)
        if why is not None:
            self.eng.drops.drop(why)

    def close(self) -> None:
        for ent in (self.acks, self.team_clock, self.cmd_sub):
            with contextlib.suppress(Exception):
                ent.undeclare()
        for n in (*self.nodes.values(), self.clock_node):
            n.close()
