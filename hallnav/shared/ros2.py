"""ROS 2 on Zenoh without a bridge: rmw_zenoh's key expressions, attachment and the CDR codec.

Pure (no zenoh): the edge's node adapter declares what this module names.
ROS 2 Jazzy and later ship ``rmw_zenoh``, where every topic is a Zenoh key and
every message a CDR payload::

    <domain_id>/<fully qualified topic, no leading slash>/<pkg>::msg::dds_::<Type>_/RIHS01_<64 hex>
    0/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a

    topic_key(7, "/robot1", "cmd_vel", TWIST)   # 7/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45...

rmw_zenoh's subscribers match the whole key, the type hash included, so the
hash must be exact: it is computed here from the type description (REP-2011,
``rosbags``' ``hash_rihs01`` over the Jazzy type store) and ``KNOWN_RIHS01``
pins the five hallnav uses (a test checks one against the other).
zenoh-bridge-ros2dds, the other way onto a ROS 2 graph, maps a topic to its
name alone (``bridge_key``: ``robot1/cmd_vel``) with the same CDR payload.

Each rmw_zenoh publication carries an attachment (``encode_attachment``): a
sequence number (int64), the source timestamp (int64, ns since the epoch) and
the publisher's 16-byte GID, in Zenoh's own serialization format -- 8-byte
little-endian integers, then the GID as a byte sequence with its LEB128
length (``0x10``), 33 bytes -- what ``zenoh.ext.z_serialize((Int64, Int64,
bytes))`` writes. Samples without one are accepted.

Payloads are CDR with the 4-byte encapsulation header, encoded and decoded
with ``rosbags`` (``serialize`` / ``deserialize`` for any Jazzy type, and one
function per message hallnav sends or reads). A payload that does not decode
raises ``Ros2DecodeError``, one line naming the type; the node counts it.
"""

from __future__ import annotations

import math
import os
import re
import struct
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import numpy as np

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"

# RIHS01 type hashes of ROS 2 Jazzy (REP-2011), as `ros2 topic info -v` prints them. Twist's is the one
# rmw_zenoh's design document shows in its example key; all five equal rosbags' hash_rihs01 (tested).
KNOWN_RIHS01 = {
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    TWIST_STAMPED: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    LASER_SCAN: "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    POSE_COV: "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
    ODOMETRY: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}

# Zenoh publisher profile per topic (hallnav.shared.session.declare_publisher): commands and scans are
# "latest" -- best effort, dropped under congestion, express, like ROS' sensor-data QoS; a late one is
# worth nothing -- and the pose is "reliable". rmw_zenoh subscribers receive either.
PROFILES = {"cmd_vel": "latest", "scan": "latest", "pose": "reliable"}

# The pose's covariance (row-major 6x6 over x, y, z, roll, pitch, yaw): hallnav has nothing better than
# odometry for now, so a constant -- 0.25 m standard deviation in x and y, 0.1 rad in yaw, zero for the
# three dimensions a wheeled base does not move in. Consumers that fuse it should treat it as a guess.
POSE_STD_XY_M = 0.25
POSE_STD_YAW_RAD = 0.1

MAX_DOMAIN_ID = 232  # the largest ROS_DOMAIN_ID ROS 2 allows on Linux
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class Ros2DecodeError(ValueError):
    """A payload that is not the CDR message it should be; one line naming the type."""


# --- names and keys -------------------------------------------------------------------


def domain_from_env(environ: dict[str, str] | None = None) -> int:
    """``ROS_DOMAIN_ID`` (0 when unset or empty), as ROS 2 reads it; ValueError names a bad one."""
    raw = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    if not raw.isdigit() or int(raw) > MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer 0..{MAX_DOMAIN_ID}, got {raw!r}")
    return int(raw)


def check_domain(domain_id: int) -> None:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"domain_id must be an integer 0..{MAX_DOMAIN_ID}, got {domain_id!r}")


def check_namespace(namespace: str) -> None:
    """A ROS namespace: empty, ``/`` or ``/a/b`` (tokens of letters, digits, ``_``, not starting with a digit)."""
    if namespace in ("", "/"):
        return
    if not namespace.startswith("/") or namespace.endswith("/") or \
            not all(_TOKEN.fullmatch(t) for t in namespace[1:].split("/")):
        raise ValueError(f"namespace must be empty or like /robot1 (ROS name tokens), got {namespace!r}")


def check_topic(topic: str) -> None:
    """A relative (``cmd_vel``, ``base/odom``) or absolute (``/odom``) ROS topic name; no ``~`` or ``{}``."""
    body = topic[1:] if topic.startswith("/") else topic
    if not body or not all(_TOKEN.fullmatch(t) for t in body.split("/")):
        raise ValueError(f"topic must be a ROS name like cmd_vel or /odom, got {topic!r}")


def fully_qualified(namespace: str, topic: str) -> str:
    """The topic's fully qualified name, as ROS resolves it: an absolute topic ignores the namespace."""
    check_namespace(namespace)
    check_topic(topic)
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def dds_type_name(msgtype: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_`` (the type chunk of an rmw_zenoh key)."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@cache
def type_hash(msgtype: str) -> str:
    """The RIHS01 hash of a Jazzy type, from its type description (REP-2011)."""
    return typestore().hash_rihs01(msgtype)


def topic_key(domain_id: int, namespace: str, topic: str, msgtype: str, hash_: str | None = None) -> str:
    """The rmw_zenoh key expression of a topic; ``hash_="*"`` matches any type hash (subscribers only)."""
    check_domain(domain_id)
    return f"{domain_id}/{fully_qualified(namespace, topic)[1:]}/{dds_type_name(msgtype)}/{hash_ or type_hash(msgtype)}"


def bridge_key(namespace: str, topic: str) -> str:
    """The key zenoh-bridge-ros2dds gives a topic (run without its own ``namespace`` option)."""
    return fully_qualified(namespace, topic)[1:]


# --- the attachment ------------------------------------------------------------------------

GID_BYTES = 16
_ATTACHMENT = struct.Struct("<qqB16s")


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to a publication."""

    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes


def encode_attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    if len(source_gid) != GID_BYTES:
        raise ValueError(f"source_gid must be {GID_BYTES} bytes, got {len(source_gid)}")
    return _ATTACHMENT.pack(sequence_number, source_timestamp_ns, GID_BYTES, source_gid)


def decode_attachment(data: bytes) -> Attachment:
    """The attachment of an rmw_zenoh sample; Ros2DecodeError if it is not one."""
    if len(data) != _ATTACHMENT.size:
        raise Ros2DecodeError(f"attachment: expected {_ATTACHMENT.size} bytes, got {len(data)}")
    seq, ts, n, gid = _ATTACHMENT.unpack(data)
    if n != GID_BYTES:
        raise Ros2DecodeError(f"attachment: source_gid length {n}, expected {GID_BYTES}")
    return Attachment(seq, ts, gid)


class AttachmentCounter:
    """One publisher's attachments: its GID and a sequence number counting from 1."""

    def __init__(self, gid: bytes | None = None) -> None:
        self.gid = os.urandom(GID_BYTES) if gid is None else gid
        self.sequence_number = 0

    def next(self, t_ns: int) -> bytes:
        self.sequence_number += 1
        return encode_attachment(self.sequence_number, t_ns, self.gid)


# --- the codec ------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def typestore():
    """rosbags' ROS 2 Jazzy type store (built once: a third of a second)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def types() -> Any:
    """The store's message classes by name (``types()[TWIST](linear=..., angular=...)``)."""
    return typestore().types


def message_definition(msgtype: str) -> str:
    """The type's ``.msg`` text with its dependencies (the ``ros2msg`` schema MCAP and rosbag2 store)."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


def serialize(msgtype: str, msg: Any) -> bytes:
    """Any Jazzy message as CDR (little-endian, with the encapsulation header)."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(msgtype: str, data: bytes) -> Any:
    """CDR bytes as a message of ``msgtype``; Ros2DecodeError, one line, if they are not one."""
    try:
        return typestore().deserialize_cdr(bytes(data), msgtype)
    except Exception as exc:  # rosbags raises SerdeError, struct.error, IndexError... all mean "not this type"
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:200]
        raise Ros2DecodeError(f"{msgtype}: not a CDR message of this type ({len(data)} bytes): {first}") from None


def stamp(t_ns: int) -> Any:
    T = types()
    return T["builtin_interfaces/msg/Time"](sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def header(t_ns: int, frame_id: str) -> Any:
    return types()["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id=frame_id)


def stamp_ns(h: Any) -> int:
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


def _twist(T, linear: float, angular: float):
    V = T["geometry_msgs/msg/Vector3"]
    return T[TWIST](linear=V(x=float(linear), y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=float(angular)))


def encode_twist(linear: float, angular: float) -> bytes:
    """``geometry_msgs/msg/Twist``: linear.x m/s forward, angular.z rad/s counter-clockwise; 52 bytes."""
    return serialize(TWIST, _twist(types(), linear, angular))


def twist_stamped(linear: float, angular: float, t_ns: int, frame_id: str) -> Any:
    """The ``geometry_msgs/msg/TwistStamped`` message object (as ``encode_twist``'s Twist, with a header)."""
    T = types()
    return T[TWIST_STAMPED](header=header(t_ns, frame_id), twist=_twist(T, linear, angular))


def encode_twist_stamped(linear: float, angular: float, t_ns: int, frame_id: str) -> bytes:
    """``geometry_msgs/msg/TwistStamped`` (what ros2_control's diff drive controller takes by default)."""
    return serialize(TWIST_STAMPED, twist_stamped(linear, angular, t_ns, frame_id))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_covariance(std_xy_m: float = POSE_STD_XY_M, std_yaw_rad: float = POSE_STD_YAW_RAD) -> np.ndarray:
    cov = np.zeros(36)
    cov[0] = cov[7] = std_xy_m ** 2
    cov[35] = std_yaw_rad ** 2
    return cov


def encode_pose(x: float, y: float, yaw: float, t_ns: int, frame_id: str,
                covariance: np.ndarray | None = None) -> bytes:
    """``geometry_msgs/msg/PoseWithCovarianceStamped`` of a planar pose in ``frame_id``."""
    T = types()
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    cov = pose_covariance() if covariance is None else np.asarray(covariance, dtype=np.float64).reshape(36)
    msg = T[POSE_COV](header=header(t_ns, frame_id),
                      pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov))
    return serialize(POSE_COV, msg)


def laserscan_ranges(bearing: np.ndarray, range_m: np.ndarray, hit: np.ndarray,
                     beams: int | None = None) -> tuple[float, float, float, np.ndarray]:
    """(angle_min, angle_max, angle_increment, ranges) of a scan given as points at uneven bearings.

    LaserScan beams are evenly spaced counter-clockwise; each point goes to the nearest beam and a
    beam keeps its closest point. A beam with no obstacle is +inf ("nothing within range_max",
    REP-117), as is a beam no point fell on.
    """
    bearing = np.asarray(bearing, dtype=float).reshape(-1)
    range_m = np.asarray(range_m, dtype=float).reshape(-1)
    hit = np.asarray(hit, dtype=bool).reshape(-1)
    n = int(beams or bearing.size)
    lo, hi = float(bearing.min()), float(bearing.max())
    inc = (hi - lo) / (n - 1) if n > 1 and hi > lo else 0.0
    ranges = np.full(n, np.inf, dtype=np.float32)
    idx = np.zeros(bearing.size, dtype=int) if inc == 0.0 else np.rint((bearing - lo) / inc).astype(int)
    for i, r in zip(idx[hit], range_m[hit], strict=True):
        ranges[i] = min(ranges[i], r)
    return lo, lo + inc * (n - 1), inc, ranges


def encode_laserscan(bearing: np.ndarray, range_m: np.ndarray, hit: np.ndarray, t_ns: int, frame_id: str,
                     range_max_m: float, range_min_m: float = 0.0, scan_time_s: float = 0.0,
                     beams: int | None = None) -> bytes:
    """``sensor_msgs/msg/LaserScan`` from a virtual scan (bearings rad + = left, ranges m, obstacle mask)."""
    T = types()
    lo, hi, inc, ranges = laserscan_ranges(bearing, range_m, hit, beams)
    msg = T[LASER_SCAN](header=header(t_ns, frame_id), angle_min=lo, angle_max=hi, angle_increment=inc,
                        time_increment=0.0, scan_time=float(scan_time_s), range_min=float(range_min_m),
                        range_max=float(range_max_m), ranges=ranges, intensities=np.zeros(0, np.float32))
    return serialize(LASER_SCAN, msg)


@dataclass(frozen=True)
class Odometry:
    """What hallnav reads of a ``nav_msgs/msg/Odometry``: the planar pose and velocity."""

    x: float
    y: float
    yaw: float
    v: float  # twist.linear.x, m/s in the child frame
    w: float  # twist.angular.z, rad/s
    t_ns: int
    frame_id: str
    child_frame_id: str


def decode_odometry(data: bytes) -> Odometry:
    """A base's odometry; Ros2DecodeError for a bad payload or a non-finite pose."""
    msg = deserialize(ODOMETRY, data)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w, msg.twist.twist.linear.x, msg.twist.twist.angular.z)
    if not all(math.isfinite(v) for v in values):
        raise Ros2DecodeError(f"{ODOMETRY}: pose or twist is not finite")
    if q.x == q.y == q.z == q.w == 0.0:
        raise Ros2DecodeError(f"{ODOMETRY}: orientation is the zero quaternion")
    return Odometry(float(p.x), float(p.y), yaw_from_quaternion(q.x, q.y, q.z, q.w),
                    float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z), stamp_ns(msg.header),
                    msg.header.frame_id, msg.child_frame_id)


def encode_odometry(odom: Odometry) -> bytes:
    """The inverse of ``decode_odometry`` (a simulated base, tests, recordings); zero covariances."""
    T = types()
    qx, qy, qz, qw = quaternion_from_yaw(odom.yaw)
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=odom.x, y=odom.y, z=0.0),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    msg = T[ODOMETRY](header=header(odom.t_ns, odom.frame_id), child_frame_id=odom.child_frame_id,
                      pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                      twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=_twist(T, odom.v, odom.w),
                                                                       covariance=np.zeros(36)))
    return serialize(ODOMETRY, msg)
