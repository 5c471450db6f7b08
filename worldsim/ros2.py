"""worldsim's robots as ROS 2 robots over rmw_zenoh (`nashteam worldsim --ros2`).

Robot r is node `worldsim` in namespace /robot<r>: it publishes `scan`
(sensor_msgs/LaserScan: the 8 rangers, bearing 0 = heading, counter-clockwise, read from
the robot's rim) and `odom` (nav_msgs/Odometry, frame `map`, which is the world's frame)
each tick, stamped with the simulated time, and obeys `cmd_vel` (geometry_msgs/Twist).
Node `worldsim_clock` publishes `/clock` (rosgraph_msgs/Clock) every tick for ROS tools
on sim time. The ROS session is a router (the robots' rmw_zenohd) that ROS tools and the
agents' ROS sessions join as clients.

Pacing (docs/ros2.md): beside each robot's topics, on the same session so that order
holds, `<domain>/<ns>/_nashteam/clock` carries a `Clock` (the stage the commands
announced, the run's end, the tick rate) whenever it changes, before that tick's
LaserScan; an agent on the sim clock answers the scan stamped t with a Twist whose
attachment timestamp is t, preceded by an `Ack` on `.../_nashteam/ack` when it acts under
a newer stage. The Twist is the robot's command for the tick of t, so a lockstep run is
the same every time. A robot without a live agent, and any robot in a paced run (--rtf),
obeys every Twist at once (teleop, ros2 topic pub, an agent on wall time).
"""

from __future__ import annotations

import contextlib
import time


from shared.wire import ros2
from shared.wire.auth import agent_role
from shared.wire.messages import Ack, Clock, Cmd, DecodeError, decode, encode
from shared.wire.transport import Inbox
from worldsim.physics import N_SENSORS

__all__ = ["RosRobots", "namespace"]


def namespace(rid: int) -> str:
    return f"/robot{rid}"


class RosRobots:
    """The engine's robots on a ROS session; `drain` feeds their Twists to the engine."""

    def __init__(self, proc, session, domain: int = 0, humble: bool = False):
        self.p, self.eng, self.s = proc, proc.engine, session
        ros2.warm()
        self.nodes, self.scan_pub, self.odom_pub, self.clock_pub = {}, {}, {}, {}
        self.sensors: dict[int, ros2.Sensors] = {}
        self.by_key: dict[str, tuple[int, str]] = {}  # key -> (robot, "cmd" | "ack")
        for i, rid in enumerate(self.eng.robot_ids):
            ns = namespace(rid)
            n = ros2.Node(session, domain, ns, "worldsim", humble, node_id=i + 1)
            self.nodes[rid] = n
            self.sensors[rid] = ros2.Sensors(
                f"robot{rid}/base_scan", "map", f"robot{rid}/base_link", N_SENSORS,
                self.eng.cfg.sensor_range, self.eng.tick_dt)
            self.scan_pub[rid] = n.publisher("scan", ros2.LASER_SCAN)
            self.odom_pub[rid] = n.publisher("odom", ros2.ODOMETRY)
            n.announce("cmd_vel", ros2.TWIST)
            self.by_key[n.key("cmd_vel", ros2.TWIST)] = (rid, "cmd")
            self.by_key[ros2.sim_key(domain, ns, "ack")] = (rid, "ack")
            self.clock_pub[rid] = session.declare_publisher(ros2.sim_key(domain, ns, "clock"),
                                                            express=True)
        # every robot's cmd_vel and acks through one subscriber, in the order they came
        import zenoh

        # bounded, drop-oldest and counted (a FifoChannel would block Zenoh's threads)
        self.inbox = Inbox(4096, self.eng.drops)
        self.sub = session.declare_subscriber(f"{domain}/*/**", self.inbox.sink("ros"),
                                              allowed_origin=zenoh.Locality.REMOTE)
        self.time_node = ros2.Node(session, domain, "/", "worldsim_clock", humble, node_id=0)
        self.time_pub = self.time_node.publisher("/clock", ros2.CLOCK)
        self.announced: tuple | None = None  # the Clock contents last sent to all
        # robots not yet known to hold the newest Clock: the tick it was first sent at (it
        # is sent again every tick until a Twist of that tick or later shows it arrived;
        # a subscription that was not there yet has missed it)
        self.unconfirmed: dict[int, int] = {}
        self.acks: dict[int, Ack] = {}  # each robot's last ack
        self.resent = 0.0

    # ---- out --------------------------------------------------------------------

    def publish_robot(self, rid: int, clock: bool = False) -> None:
        """Robot rid's sensors of this tick (its Clock first, when asked: a join), the
        Odometry last: an agent on the sim clock wakes for it only (agent.ros2body)."""
        eng = self.eng
        if clock:
            self.unconfirmed.setdefault(rid, eng.tick)
        if rid in self.unconfirmed:
            self._clock(rid)
        x, y, th = eng.physics.pose(rid)
        vel, om = eng.physics.velocity(rid)
        t, rng = eng.t, eng.physics.ranges(rid)
        sensors = self.sensors[rid]
        self.scan_pub[rid].put(sensors.fill_scan(t, rng))
        self.odom_pub[rid].put(sensors.fill_odom(t, x, y, th, vel, om))

    def publish_tick(self) -> None:
        """/clock; every robot's Clock if what it says changed; every robot's sensors."""
        eng = self.eng
        self.time_pub.put(ros2.clock(eng.t))
        now = (eng.epoch_stage, eng.ended)
        if now != self.announced:
            self.announced = now
            self.unconfirmed = dict.fromkeys(eng.robot_ids, eng.tick)
        for rid in eng.robot_ids:
            self.publish_robot(rid)

    def _clock(self, rid: int) -> None:
        eng = self.eng
        e, s = eng.epoch_stage
        msg = encode(Clock("worldsim", eng.tick, eng.t, e, s, eng.ended, eng.cfg.tick_hz))
        key = str(self.clock_pub[rid].key_expr)
        self.clock_pub[rid].put(msg, attachment=self.p.keys.tag(key, msg, (agent_role(rid),)))

    # ---- in ---------------------------------------------------------------------

    def drain(self) -> None:
        """Take every Twist and Ack in arrival order: a robot with a live agent in
        lockstep gets the Twist as its command for the tick its timestamp names (under
        the stage of the Ack just before it), any other robot at once."""
        self._resend()
        while (s := self.inbox.try_recv()) is not None:
            rk = self.by_key.get(str(s.key_expr))
            if rk is None:
                continue  # not one of our robots' inputs
            if rk[1] == "ack":
                self._take_ack(s, rk[0])
            else:
                self._take_twist(s, rk[0])

    def _resend(self) -> None:
        """While the world waits for a live robot that may have missed its Clock (its
        agent's subscription was not there yet when it went out), send it again with the
        robot's sensors of this tick, every 50 ms (the agent takes a stamp once)."""
        now = time.monotonic()
        if not self.unconfirmed or now - self.resent < 0.05:
            return
        self.resent = now
        for rid in [r for r in self.unconfirmed if r in self.p.live]:
            self.publish_robot(rid)

    def _take_twist(self, s, rid: int) -> None:
        eng = self.eng
        try:
            msg, _, ts, _ = ros2.Node.take_ts(s, ros2.TWIST)
        except DecodeError:
            eng.drops.drop("ros:cmd_vel")
            return
        vw = (float(msg.linear.x), float(msg.angular.z))
        if not eng.cfg.lockstep or rid not in self.p.live:
            self._apply(Cmd(str(rid), rid, eng.tick, *vw))
            return
        tick = round(ts * eng.cfg.tick_hz / 1e9)
        if self.unconfirmed.get(rid, tick + 1) <= tick:
            del self.unconfirmed[rid]
        a = self.acks.get(rid)
        es = (a.epoch, a.stage) if a is not None and a.tick == tick else (0, 0)
        self._apply(Cmd(str(rid), rid, tick, *vw, *es))

    def _take_ack(self, s, rid: int) -> None:
        if not self.p.keys.check(s, agent_role(rid)):
            self.eng.drops.drop("ack:auth")
            return
        try:
            a = decode(s.payload.to_bytes(), Ack)
            if a.robot != rid:
                raise DecodeError("ack for another robot")
        except DecodeError:
            self.eng.drops.drop("ack:malformed")
            return
        self.acks[rid] = a

    def _apply(self, cmd: Cmd) -> None:
        why = self.eng.accept(cmd.robot, cmd)
        if why is not None:
            self.eng.drops.drop(why)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.sub.undeclare()
        for pub in self.clock_pub.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        for n in (*self.nodes.values(), self.time_node):
            n.close()
