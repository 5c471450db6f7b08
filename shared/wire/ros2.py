"""ROS 2 over rmw_zenoh, with no ROS installed: every ROS key, token and payload here.

Follows rmw_zenoh's docs/design.md (Jazzy and later):

    data key     <domain>/<fq topic without its leading />/<pkg>::msg::dds_::<Type>_/<RIHS01_hash>
    liveliness   @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>
                 /<node>[/<fq topic>/<dds type>/<hash>/<qos>]   (names mangled: / -> %, empty -> %)
    payload      CDR with its 4-byte encapsulation header (rosbags' typestore serialises)
    attachment   int64 sequence number, int64 source timestamp (ns), 1-byte length 16, 16-byte
                 GID: 33 bytes, little endian; rmw_zenoh subscribers need it on every sample

Humble's rmw_zenoh has no type hashes: keys and tokens carry `TypeHashNotSupported`
(`humble=True`). Message definitions and RIHS01 hashes come from rosbags (the Jazzy
store). Payloads that do not parse raise DecodeError: callers drop and count them.

Ticks on real robots: a ROS stamp s (ns) is team tick floor(s * TICK_HZ / 1e9)
(`stamp_tick`), for the agents' LaserScans and the pose bridge's poses alike, so an
agent's event and the poses the coordinator checks it against count time the same way.
A robot's scans and poses share its clock; across robots the clocks are taken to agree
(NTP) to well within a tick.

A robot's ROS side (`RosBodyConfig`: namespace, domain, its router, topics, the map
frame's place in the world's) is here too: the agent's ROS body drives the robot with
it, the pose bridge (worldsim.posebridge) reads the robot's poses with it.
"""

from __future__ import annotations

import json
import math
import os
import struct
import time
from dataclasses import dataclass, fields, replace
from functools import lru_cache

from shared.wire.messages import DecodeError

__all__ = ["LASER_SCAN", "ODOMETRY", "POSE_COV", "TWIST", "CLOCK", "TYPES", "typestore",
           "dds_name", "type_hash", "fq_name", "mangle", "data_key", "qos_string", "node_token",
           "entity_token", "pack_attachment", "parse_attachment", "encode", "decode",
           "parse_token", "sim_key", "Node", "NO_HASH", "ADMIN", "stamp", "stamp_ns", "laser_scan",
           "odometry", "pose_cov", "twist", "clock", "planar_pose", "Sensors", "warm",
           "RosBodyConfig", "to_world", "TICK_HZ", "stamp_tick"]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST = "geometry_msgs/msg/Twist"
CLOCK = "rosgraph_msgs/msg/Clock"
TYPES = (LASER_SCAN, ODOMETRY, POSE_COV, TWIST, CLOCK)
ADMIN = "@ros2_lv"
NO_HASH = "TypeHashNotSupported"  # Humble
_ATT = struct.Struct("<qqB16s")  # 33 bytes
_MAX_PAYLOAD = 1 << 20
TICK_HZ = 20  # the team's tick clock on real robots: worldsim's control rate


@lru_cache(maxsize=1)
def typestore():
    """rosbags' Jazzy typestore (message classes, CDR, RIHS01 hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def dds_name(ros_type: str) -> str:
    """'sensor_msgs/msg/LaserScan' -> 'sensor_msgs::msg::dds_::LaserScan_'."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@lru_cache(maxsize=None)
def type_hash(ros_type: str, humble: bool = False) -> str:
    return NO_HASH if humble else typestore().hash_rihs01(ros_type)


def fq_name(namespace: str, topic: str) -> str:
    """The fully qualified topic: `topic` under `namespace` unless absolute."""
    if topic.startswith("/"):
        return topic
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{topic}"


def mangle(name: str) -> str:
    return "%" if name in ("", "/") else name.replace("/", "%")


def data_key(domain: int, fq_topic: str, ros_type: str, humble: bool = False) -> str:
    return f"{domain}/{fq_topic.lstrip('/')}/{dds_name(ros_type)}/{type_hash(ros_type, humble)}"


def qos_string(reliable: bool = True, depth: int = 10) -> str:
    """rmw_zenoh's QoS chunk: defaults left empty (reliable, volatile, keep-last)."""
    return f"{'' if reliable else '2'}::,{depth}:,:,:,,"


def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str) -> str:
    return f"{ADMIN}/{domain}/{zid}/{node_id}/{node_id}/NN/%/{mangle(namespace)}/{mangle(node)}"


def entity_token(domain: int, zid: str, node_id: int, entity_id: int, kind: str,
                 namespace: str, node: str, fq_topic: str, ros_type: str, qos: str,
                 humble: bool = False) -> str:
    """A publisher's (MP) or subscription's (MS) token."""
    return (f"{ADMIN}/{domain}/{zid}/{node_id}/{entity_id}/{kind}/%/{mangle(namespace)}/"
            f"{mangle(node)}/{mangle(fq_topic)}/{dds_name(ros_type)}/"
            f"{type_hash(ros_type, humble)}/{qos}")


def parse_token(key: str) -> dict | None:
    """The fields of an @ros2_lv token (None if it is not one)."""
    p = str(key).split("/")
    if len(p) < 9 or p[0] != ADMIN or p[5] not in ("NN", "MP", "MS", "SS", "SC"):
        return None
    out = {"domain": p[1], "zid": p[2], "node_id": p[3], "entity_id": p[4], "kind": p[5],
           "namespace": p[7].replace("%", "/"), "node": p[8]}
    if len(p) >= 13:
        out.update(topic=p[9].replace("%", "/"), type=p[10], hash=p[11], qos=p[12])
    return out


def sim_key(domain: int, namespace: str, what: str) -> str:
    """A simulator's pacing key beside a robot's topics (`clock` or `ack`, msgpack, not a
    ROS topic: ROS tools never subscribe it): `<domain>/<ns>/_nashteam/<what>`. Riding
    on the robot's session, it keeps its order with the robot's ROS samples."""
    return f"{domain}/{namespace.strip('/')}/_nashteam/{what}"


def pack_attachment(seq: int, ts_ns: int, gid: bytes) -> bytes:
    return _ATT.pack(seq, ts_ns, 16, gid)


def parse_attachment(att: bytes | None) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID); DecodeError if malformed."""
    if att is None or len(att) != _ATT.size:
        raise DecodeError("attachment is not 33 bytes")
    seq, ts, n, gid = _ATT.unpack(att)
    if n != 16:
        raise DecodeError("attachment GID length is not 16")
    return seq, ts, gid


def encode(msg, ros_type: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, ros_type))


def decode(payload: bytes, ros_type: str):
    """The message of a CDR payload; DecodeError for anything that does not parse."""
    if len(payload) < 4 or len(payload) > _MAX_PAYLOAD or payload[0] != 0 or payload[1] not in (0, 1):
        raise DecodeError("not a CDR payload")
    try:
        return typestore().deserialize_cdr(payload, ros_type)
    except Exception as e:  # rosbags raises assorted errors on truncated data
        raise DecodeError(f"bad CDR for {ros_type}: {type(e).__name__}") from None


class _Publisher:
    """One rmw_zenoh publisher: its key, its MP token, its GID and sequence numbers."""

    def __init__(self, node: "Node", fq: str, ros_type: str, entity_id: int):
        self.ros_type, self.fq = ros_type, fq
        self.key = data_key(node.domain, fq, ros_type, node.humble)
        self.gid = os.urandom(16)
        self.seq = 0
        import zenoh

        self._pub = node.session.declare_publisher(
            self.key, encoding="application/cdr", express=True,
            congestion_control=zenoh.CongestionControl.BLOCK)
        self._token = node.session.liveliness().declare_token(entity_token(
            node.domain, node.zid, node.node_id, entity_id, "MP", node.namespace, node.name,
            fq, ros_type, qos_string(), node.humble))

    def put(self, msg, ts_ns: int | None = None) -> int:
        """Publish `msg` (source timestamp `ts_ns`, default now); its sequence number."""
        return self.put_raw(encode(msg, self.ros_type), ts_ns)

    def put_raw(self, payload: bytes, ts_ns: int | None = None) -> int:
        self.seq += 1
        self._pub.put(payload, attachment=pack_attachment(
            self.seq, time.time_ns() if ts_ns is None else ts_ns, self.gid))
        return self.seq

    def close(self) -> None:
        for ent in (self._token, self._pub):
            try:
                ent.undeclare()
            except Exception:
                pass


class Node:
    """A ROS 2 node on a Zenoh session: its NN token, publishers and subscriptions.

    `subscribe(topic, type, sink)` hands `sink` the raw zenoh samples (callers decode
    off the network thread); `take(sample, type)` decodes one: (message, seq, gid) or
    DecodeError."""

    def __init__(self, session, domain: int, namespace: str, name: str, humble: bool = False,
                 node_id: int = 0):
        self.session, self.domain, self.humble = session, domain, humble
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.name, self.node_id = name, node_id
        self.zid = str(session.zid())
        self._next = node_id * 1000  # entity ids are unique in the session
        self._ents: list = []
        self._ents.append(session.liveliness().declare_token(
            node_token(domain, self.zid, self.node_id, self.namespace, name)))

    def _entity_id(self) -> int:
        self._next += 1
        return self._next

    def topic(self, topic: str) -> str:
        return fq_name(self.namespace, topic)

    def publisher(self, topic: str, ros_type: str) -> _Publisher:
        pub = _Publisher(self, self.topic(topic), ros_type, self._entity_id())
        self._ents.append(pub)
        return pub

    def subscribe(self, topic: str, ros_type: str, sink):
        """A subscription delivering into `sink` (a callback or a channel); the subscriber."""
        sub = self.session.declare_subscriber(self.key(topic, ros_type), sink)
        self._ents.append(sub)
        self.announce(topic, ros_type)
        return sub

    def key(self, topic: str, ros_type: str) -> str:
        return data_key(self.domain, self.topic(topic), ros_type, self.humble)

    def announce(self, topic: str, ros_type: str) -> None:
        """The MS token of a subscription whose samples arrive through a shared
        (wildcard) subscriber: in the graph it is a subscription like any other."""
        self._ents.append(self.session.liveliness().declare_token(entity_token(
            self.domain, self.zid, self.node_id, self._entity_id(), "MS", self.namespace,
            self.name, self.topic(topic), ros_type, qos_string(), self.humble)))

    @staticmethod
    def take(sample, ros_type: str):
        """(message, sequence number, GID) of a sample; DecodeError if malformed."""
        msg, seq, _, gid = Node.take_ts(sample, ros_type)
        return msg, seq, gid

    @staticmethod
    def take_ts(sample, ros_type: str):
        """(message, sequence number, source timestamp ns, GID)."""
        att = sample.attachment
        seq, ts, gid = parse_attachment(None if att is None else att.to_bytes())
        return decode(sample.payload.to_bytes(), ros_type), seq, ts, gid

    def close(self) -> None:
        for ent in reversed(self._ents):
            try:
                (ent.close if isinstance(ent, _Publisher) else ent.undeclare)()
            except Exception:
                pass
        self._ents.clear()


# ---- the messages nashteam sends and reads (rosbags classes) -------------------------

def stamp(t: float):
    """builtin_interfaces/Time of `t` seconds (whole nanoseconds)."""
    sec, nanosec = _sec_nsec(t)
    return typestore().types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _sec_nsec(t: float) -> tuple[int, int]:
    ns = round(t * 1e9)
    return ns // 10**9, ns % 10**9


def stamp_ns(st) -> int:
    return st.sec * 10**9 + st.nanosec


def stamp_tick(ns: int) -> int:
    """The team tick of a stamp in ns: floor(ns * TICK_HZ / 1e9), in whole numbers."""
    return ns * TICK_HZ // 10**9


def _header(t: float, frame: str):
    return typestore().types["std_msgs/msg/Header"](stamp=stamp(t), frame_id=frame)


def laser_scan(t: float, frame: str, ranges, range_max: float, angle_min: float = 0.0,
               increment: float = 0.7853981633974483, scan_time: float = 0.05):
    import numpy as np

    rs = np.asarray(ranges, dtype=np.float32)
    return typestore().types[LASER_SCAN](
        header=_header(t, frame), angle_min=angle_min,
        angle_max=angle_min + increment * (len(rs) - 1), angle_increment=increment,
        time_increment=0.0, scan_time=scan_time, range_min=0.0, range_max=range_max,
        ranges=rs, intensities=np.zeros(0, dtype=np.float32))


def _pose(x: float, y: float, theta: float):
    T, (z, w) = typestore().types, _yaw_zw(theta)
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=z, w=w))


def _yaw_zw(theta: float) -> tuple[float, float]:
    """The z and w of the quaternion of a rotation by `theta` about the vertical."""
    return math.sin(theta / 2), math.cos(theta / 2)


@lru_cache(maxsize=1)
def _no_covariance():
    import numpy as np

    z = np.zeros(36, dtype=np.float64)
    z.flags.writeable = False
    return z


def odometry(t: float, frame: str, child: str, x: float, y: float, theta: float,
             vel: float = 0.0, omega: float = 0.0):
    T, cov = typestore().types, _no_covariance()
    return T[ODOMETRY](
        header=_header(t, frame), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, theta), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(vel, omega), covariance=cov))


def pose_cov(t: float, frame: str, x: float, y: float, theta: float):
    import numpy as np

    T = typestore().types
    return T[POSE_COV](header=_header(t, frame), pose=T["geometry_msgs/msg/PoseWithCovariance"](
        pose=_pose(x, y, theta), covariance=np.zeros(36, dtype=np.float64)))


def twist(vel: float, omega: float):
    T = typestore().types
    v3 = T["geometry_msgs/msg/Vector3"]
    return T[TWIST](linear=v3(x=vel, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=omega))


def clock(t: float):
    return typestore().types[CLOCK](clock=stamp(t))


class Sensors:
    """One robot's LaserScan and Odometry, built once by `laser_scan` and `odometry` and
    refilled every tick in place: the same message (and so the same CDR) as building it
    anew, without the ~20 objects a tick that costs (a simulator publishes these for
    every robot at every tick)."""

    def __init__(self, scan_frame: str, odom_frame: str, child: str, n_rays: int,
                 range_max: float, scan_time: float):
        self.scan = laser_scan(0.0, scan_frame, [0.0] * n_rays, range_max, scan_time=scan_time)
        self.odom = odometry(0.0, odom_frame, child, 0.0, 0.0, 0.0)

    def fill_scan(self, t: float, ranges):
        _restamp(self.scan.header.stamp, t)
        self.scan.ranges[:] = ranges
        return self.scan

    def fill_odom(self, t: float, x: float, y: float, theta: float, vel: float, omega: float):
        o = self.odom
        _restamp(o.header.stamp, t)
        p = o.pose.pose
        p.position.x, p.position.y = x, y
        p.orientation.z, p.orientation.w = _yaw_zw(theta)
        o.twist.twist.linear.x, o.twist.twist.angular.z = vel, omega
        return o


def _restamp(st, t: float) -> None:
    """`st` (builtin_interfaces/Time) set to what `stamp(t)` builds."""
    st.sec, st.nanosec = _sec_nsec(t)


def planar_pose(msg) -> tuple[float, float, float, int]:
    """(x, y, yaw, stamp ns) of an Odometry or a PoseWithCovarianceStamped."""
    p = msg.pose.pose
    q = p.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return p.position.x, p.position.y, yaw, stamp_ns(msg.header.stamp)


def warm() -> None:
    """Have rosbags build its serialisers for every type used now (it does so on first
    use, a few hundred ms of CPU), not at the first message of a run."""
    for msg, t in ((laser_scan(0.0, "", [0.0] * 8, 1.0), LASER_SCAN),
                   (odometry(0.0, "", "", 0.0, 0.0, 0.0), ODOMETRY),
                   (pose_cov(0.0, "", 0.0, 0.0, 0.0), POSE_COV), (twist(0.0, 0.0), TWIST),
                   (clock(0.0), CLOCK)):
        decode(encode(msg, t), t)


# ---- a robot's ROS side --------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class RosBodyConfig:
    """The ROS side of one robot; `load(path)` reads a JSON file of these fields."""

    namespace: str = "/"
    domain: int = 0
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)  # the robot's rmw_zenohd
    node: str = "nashteam_agent"
    scan_topic: str = "scan"
    pose_topic: str = "odom"
    pose_type: str = "odometry"  # or "pose": geometry_msgs/PoseWithCovarianceStamped
    cmd_topic: str = "cmd_vel"
    map_to_world: tuple[float, float, float] = (0.0, 0.0, 0.0)  # dx, dy (m), dtheta (rad)
    max_linear: float = 0.5  # |v| limit, m/s
    max_angular: float = 2.0  # |omega| limit, rad/s
    range_cap: float = 4.0  # rangers read at most this (the controller's sensor reach)
    range_offset: float = 0.0  # subtracted from every ray (scanner centre -> robot rim)
    ray_window: float = 0.0  # rad either side of a ranger's bearing; 0: the nearest ray
    humble: bool = False  # no type hashes in keys and tokens
    sim_clock: bool = False  # paced by worldsim --ros2's Clock (lockstep runs)

    @classmethod
    def load(cls, path: str | None, **over) -> "RosBodyConfig":
        d = json.loads(open(path, encoding="utf-8").read()) if path else {}
        return cls.parse(d, path or "", **over)

    @classmethod
    def parse(cls, d, where: str = "", **over) -> "RosBodyConfig":
        """The config of a JSON object of these fields with `over` laid on top (None: not
        given); ValueError naming `where`, the field and what to write instead."""
        at = f"{where}: " if where else ""
        if not isinstance(d, dict):
            raise ValueError(f'{at}write a JSON object of ROS settings, e.g. '
                             f'{{"namespace": "/robot1", "connect": ["tcp/192.168.1.11:7447"]}}')
        default = cls()
        for k, v in d.items():
            if not hasattr(default, k):
                raise ValueError(f"{at}unknown field {k!r}; the fields are "
                                 + ", ".join(f.name for f in fields(cls)))
            _check_field(at, k, v, getattr(default, k))
        cfg = replace(default, **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        cfg = replace(cfg, **{k: v for k, v in over.items() if v is not None})
        if cfg.pose_type not in ("odometry", "pose"):
            raise ValueError(f'{at}pose_type {cfg.pose_type!r}: give "odometry" (nav_msgs/'
                             f'Odometry) or "pose" (geometry_msgs/PoseWithCovarianceStamped)')
        return cfg


def _check_field(at: str, name: str, v, default) -> None:
    """A JSON value of the type of the field's default (ValueError: what to write)."""
    def number(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    if name == "connect":
        ok, want = isinstance(v, list) and bool(v) and all(isinstance(e, str) for e in v), \
            'a list of endpoints, e.g. ["tcp/192.168.1.11:7447"]'
    elif name == "map_to_world":
        ok, want = isinstance(v, list) and len(v) == 3 and all(map(number, v)), \
            "[dx, dy, dtheta] (m, m, rad), e.g. [1.5, -0.5, 0.0]"
    elif isinstance(default, bool):
        ok, want = isinstance(v, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an integer >= 0"
    elif isinstance(default, float):
        ok, want = number(v), "a number"
    else:
        ok, want = isinstance(v, str) and bool(v), "a non-empty string"
    if not ok:
        raise ValueError(f"{at}{name} {json.dumps(v)}: give {want}")


def to_world(x: float, y: float, theta: float, tf: tuple[float, float, float]):
    """A map-frame pose in the world's frame: rotate by dtheta, then shift by (dx, dy)."""
    dx, dy, dth = tf
    if dth == 0.0:
        return x + dx, y + dy, theta
    c, s = math.cos(dth), math.sin(dth)
    th = math.atan2(math.sin(theta + dth), math.cos(theta + dth))
    return c * x - s * y + dx, s * x + c * y + dy, th
