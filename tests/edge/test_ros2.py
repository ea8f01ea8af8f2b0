"""The edge on a ROS 2 base over Zenoh, no bridge process: rmw_zenoh keys and CDR, read back independently.

The real EdgeNode (loop, camera thread, inference worker, Zenoh session) runs
with ``drive: {type: ros2, domain_id: 7, namespace: /robot1}`` against a hub
on a free loopback port. A plain Zenoh client stands in for the ROS 2 graph:
it subscribes to the keys as rmw_zenoh's design document spells them (written
out here, not built by hallnav), decodes with rosbags, and plays the base's
``nav_msgs/Odometry`` -- from a pose offset from hallnav's zero, so that the
edge's odometry and published pose can only have come from it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import defaultdict

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from hallnav.edge.node import EdgeNode
from hallnav.shared.session import payload_bytes
from tests.edge.scripted import ScriptedPerception, scripted_config, scripted_factory, wait_until
from tests.edge.test_node import command

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TWIST_KEY = "7/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/" \
            "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"   # rmw_zenoh's design doc


def rmw_key(topic, pkg, name):
    return f"7/robot1/{topic}/{pkg}::msg::dds_::{name}_/{TS.hash_rihs01(f'{pkg}/msg/{name}')}"


class RosGraph:
    """What a ROS 2 node would see: decoded messages by topic, with their attachments."""

    def __init__(self, session, keys: dict[str, tuple[str, str]]):
        self.lock = threading.Lock()
        self.got: dict[str, list] = defaultdict(list)
        self.subs = [session.declare_subscriber(key, self._cb(name, msgtype))
                     for name, (key, msgtype) in keys.items()]

    def _cb(self, name, msgtype):
        def on(sample):
            msg = TS.deserialize_cdr(payload_bytes(sample), msgtype)
            attachment = None if sample.attachment is None else sample.attachment.to_bytes()
            with self.lock:
                self.got[name].append((msg, attachment))
        return on

    def items(self, name):
        with self.lock:
            return list(self.got[name])

    def last(self, name):
        items = self.items(name)
        return items[-1][0] if items else None


def wait(predicate, timeout=10.0, what="condition"):
    return wait_until(predicate, timeout, what)


def odometry_cdr(x, y, yaw):
    """A base's nav_msgs/Odometry, built with rosbags alone."""
    P, Q = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    V = T["geometry_msgs/msg/Vector3"]
    now = time.time_ns()
    msg = T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=now // 10**9, nanosec=now % 10**9),
                                        frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=P(x=x, y=y, z=0.0),
                                             orientation=Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=V(x=0.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))
    return bytes(TS.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def zenoh_attachment(seq):
    """rmw_zenoh's attachment as zenoh-python's own serializer writes it: int64 seq, int64 time, 16-byte GID."""
    import zenoh.ext as zx

    return zx.z_serialize((zx.Int64(seq), zx.Int64(time.time_ns()), b"\x07" * 16))


@pytest.fixture
def ros2_edge(zenoh_hub, small_map):
    _, port = zenoh_hub
    started = []

    def start(**drive):
        perception = ScriptedPerception()
        cfg = scripted_config(port, drive={"type": "ros2", "domain_id": 7, "namespace": "/robot1", **drive})
        node = EdgeNode(cfg, small_map, lockstep=False, parts_factory=scripted_factory(perception))
        node.open()
        perception.drive = node.parts.drive   # the scripted world follows the base's odometry
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        started.append((node, thread))
        return node

    yield start
    for node, thread in started:
        node.stop_event.set()
        thread.join(timeout=5.0)
        node.close()
        assert not thread.is_alive()


def teleop_until(client, graph, name, moving, timeout=10.0):
    """Teleop forward (refreshing the deadman) until the base has a command with linear.x > 0."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert command(client, "teleop", teleop_v=0.3, teleop_w=0.0, deadman=True).accepted
        if any(moving(m) for m, _ in graph.items(name)):
            return
        time.sleep(0.1)
    raise AssertionError("the base never got a forward command")


def test_edge_speaks_rmw_zenoh_and_drives_on_the_bases_odometry(ros2_edge, zenoh_client, caplog):
    graph = RosGraph(zenoh_client, {
        "cmd_vel": (TWIST_KEY, "geometry_msgs/msg/Twist"),
        "scan": (rmw_key("scan", "sensor_msgs", "LaserScan"), "sensor_msgs/msg/LaserScan"),
        "pose": (rmw_key("pose", "geometry_msgs", "PoseWithCovarianceStamped"),
                 "geometry_msgs/msg/PoseWithCovarianceStamped"),
    })
    # A long odometry timeout: on a loaded machine the burst of readings below must not read as a gap.
    node = ros2_edge(odom_timeout_s=30.0)
    drive = node.parts.drive
    assert node.ros2 is not None and node.ros2.keys["cmd_vel"] == TWIST_KEY

    # What the edge publishes, on rmw_zenoh's keys, decodes as the ROS 2 types, with rmw_zenoh's attachment.
    wait(lambda: graph.items("scan") and graph.items("pose") and graph.items("cmd_vel"), what="scan, pose, cmd_vel")
    scan = graph.last("scan")
    assert len(scan.ranges) == 64 and scan.header.frame_id == "base_link" and scan.range_max == 8.0
    assert scan.angle_min < 0 < scan.angle_max and scan.angle_increment > 0
    twist = graph.last("cmd_vel")
    assert (twist.linear.x, twist.angular.z) == (0.0, 0.0)   # idle
    seqs = []
    for _, att in graph.items("cmd_vel")[:3]:
        assert att is not None and len(att) == 33 and att[16] == 16   # int64, int64, then the 16-byte GID
        seqs.append(int.from_bytes(att[:8], "little", signed=True))
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)

    # The base reports an odometry pose offset from hallnav's zero and moving: the edge's odometry follows it.
    odom_key = rmw_key("odom", "nav_msgs", "Odometry")
    x0, y0, yaw = 5.0, -3.0, 0.5
    steps = 20
    for i in range(steps + 1):
        s = 0.05 * i
        payload = odometry_cdr(x0 + s * math.cos(yaw), y0 + s * math.sin(yaw), yaw)
        if i % 2:
            zenoh_client.put(odom_key, payload, attachment=zenoh_attachment(i))
        else:
            zenoh_client.put(odom_key, payload)   # rmw_zenoh attaches one; a sample without is taken too
    wait(lambda: drive.odometry_readings == steps + 1, what="all odometry readings applied")
    x_end, y_end = x0 + 1.0 * math.cos(yaw), y0 + 1.0 * math.sin(yaw)
    assert drive.odometry_m == pytest.approx(1.0, abs=1e-6)   # 1 m travelled, though the edge commanded nothing
    assert drive.yaw_rad == pytest.approx(yaw)

    def pose_at_end():
        p = graph.last("pose")
        return p is not None and abs(p.pose.pose.position.x - x_end) < 1e-6 and p
    pose = wait(pose_at_end, what="the published pose to be the base's").pose.pose
    assert pose.position.y == pytest.approx(y_end)
    assert 2 * math.atan2(pose.orientation.z, pose.orientation.w) == pytest.approx(yaw)
    assert graph.last("pose").header.frame_id == "odom"

    # A bad CDR payload on the odometry key is counted and logged; the callback does not raise, the edge goes on.
    with caplog.at_level(logging.WARNING):
        zenoh_client.put(odom_key, b"\x00\x01\x00\x00 this is not odometry")
        wait(lambda: drive.bad_odometry == 1, what="the bad payload to be counted")
    assert "bad odometry payload" in caplog.text
    poses_before = len(graph.items("pose"))
    wait(lambda: len(graph.items("pose")) > poses_before + 3, what="pose after the bad payload")

    # Commands reach the base as Twist; the base reports no motion, so the edge's odometry does not move either
    # (a dead-reckoning drive would count the commands as travel).
    teleop_until(zenoh_client, graph, "cmd_vel", lambda m: m.linear.x > 0.0)
    assert max(m.linear.x for m, _ in graph.items("cmd_vel")) <= 0.3
    assert drive.odometry_m == pytest.approx(1.0, abs=1e-6) and not drive.dead_reckoning


def test_edge_through_zenoh_bridge_ros2dds_keys_with_twist_stamped(ros2_edge, zenoh_client):
    graph = RosGraph(zenoh_client, {"cmd_vel": ("robot1/cmd_vel", "geometry_msgs/msg/TwistStamped"),
                                    "pose": ("robot1/pose", "geometry_msgs/msg/PoseWithCovarianceStamped")})
    node = ros2_edge(transport="bridge", cmd_vel_type="twist_stamped", scan_topic="")
    drive = node.parts.drive
    wait(lambda: graph.items("cmd_vel") and graph.items("pose"), what="cmd_vel and pose")
    msg, attachment = graph.items("cmd_vel")[-1]
    assert attachment is None and msg.header.frame_id == "base_link" and msg.twist.linear.x == 0.0
    zenoh_client.put("robot1/odom", odometry_cdr(-2.0, 4.0, -1.0))
    wait(lambda: drive.odometry_readings == 1, what="the odometry reading")

    def moved():
        p = graph.last("pose")
        return p is not None and p.pose.pose.position.x == -2.0 and p
    assert wait(moved, what="the base's pose").pose.pose.position.y == 4.0
