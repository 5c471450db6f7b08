"""The robot the agent drives: a `Body` gives it scans and takes its velocity commands.

Everything above the body (planner replica, controller, lockstep loop) sees only
`Scan`s (8 rangers, a localised pose, the tick and the stage it announces) and calls
`command`. Two bodies: `WorldsimBody` (worldsim's own keys, msgpack; the default) and
`agent.ros2body.Ros2Body` (a ROS 2 robot over rmw_zenoh: docs/ros2.md), imported only
when asked for, so a worldsim agent never loads rosbags.
"""

from __future__ import annotations

from typing import Protocol

from shared.wire import keys
from shared.wire.messages import Cmd, DecodeError, Scan, decode, encode

__all__ = ["Body", "WorldsimBody", "make_body"]


class Body(Protocol):
    kinds: tuple[str, ...]  # the inbox tags its samples are filed under

    def declare(self, inbox) -> None:
        """Subscribe the body's inputs into `inbox` (under `kinds`)."""

    def take(self, kind: str, sample) -> Scan | None:
        """The scan a sample completes, if any (malformed input: dropped and counted)."""

    def command(self, tick: int, vel: float, omega: float, epoch: int, stage: int) -> None:
        """Answer the scan of `tick`; (0, 0) stops the robot."""

    def hold(self, tick: int, epoch: int, stage: int) -> None:
        """The scan of `tick` is answered once the next stage exists (an event was just
        reported): say so where the world can use it (lockstep worldsim), else nothing."""

    def team(self, alive: bool) -> None:
        """The coordinator's token came or went."""

    def close(self) -> None:
        """Stop the robot and undeclare everything."""


class WorldsimBody:
    """worldsim's robot: Scans on world/robot/<id>/scan, Cmds on world/robot/<id>/cmd."""

    kinds = ("scan",)

    def __init__(self, session, cfg, drops):
        self.s, self.cfg, self.drops = session, cfg, drops
        self.team_name, self.robot = cfg.zenoh.team, cfg.robot
        self.pub = session.declare_publisher(keys.cmd(self.team_name, self.robot), express=True)

    def declare(self, inbox) -> None:
        self.s.declare_subscriber(keys.scan(self.team_name, self.robot), inbox.sink("scan"))

    def take(self, kind: str, sample) -> Scan | None:
        if not self.cfg.keys.check(sample, "worldsim"):
            self.drops.drop("auth:scan")
            return None
        try:
            scan = decode(sample.payload.to_bytes(), Scan)
            if scan.robot != self.robot or scan.sender != "worldsim":
                raise DecodeError("scan for another robot")
        except DecodeError:
            self.drops.drop("scan")
            return None
        return scan

    def command(self, tick: int, vel: float, omega: float, epoch: int, stage: int) -> None:
        self._put(Cmd(str(self.robot), self.robot, tick, vel, omega, epoch, stage))

    def hold(self, tick: int, epoch: int, stage: int) -> None:
        self._put(Cmd(str(self.robot), self.robot, tick, 0.0, 0.0, epoch, stage, hold=True))

    def _put(self, cmd: Cmd) -> None:
        payload = encode(cmd)
        self.pub.put(payload, attachment=self.cfg.keys.tag(str(self.pub.key_expr), payload,
                                                           ("worldsim",)))

    def team(self, alive: bool) -> None:
        return None  # worldsim brakes a robot whose commands stop (cmd_timeout)

    def close(self) -> None:
        return None  # the session's close undeclares the publisher


def make_body(cfg, model, session, drops) -> Body:
    """The body `cfg.body` names ("worldsim" or "ros2")."""
    if cfg.body == "ros2":
        from agent.ros2body import Ros2Body

        return Ros2Body(cfg, model, session, drops)
    return WorldsimBody(session, cfg, drops)
