"""Drive limits and backends, the loop timer, and the edge config (hallnav/edge/{drive,timing,config}.py)."""

from __future__ import annotations

import logging
import math
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from hallnav.edge import config as C
from hallnav.edge.drive import CmdVelDrive, Ros2Drive, VelocityLimiter, ros2_keys, twist_cdr
from hallnav.edge.perception import Scan
from hallnav.edge.timing import LoopTimer
from hallnav.shared import ros2
from hallnav.shared.config import ConfigError
from hallnav.shared.messages import CmdVel
from tests.conftest import REPO


def test_limiter_caps_speed_and_acceleration():
    lim = VelocityLimiter(C.DriveConfig(max_speed_mps=1.0, accel_mps2=0.5, decel_mps2=2.0, max_turn_rate_radps=1.0,
                                        angular_accel_radps2=10.0))
    assert lim.limit(5.0, 0.0, 0.1) == (pytest.approx(0.05), 0.0)
    for _ in range(100):
        v, _ = lim.limit(5.0, 3.0, 0.1)
    assert v == 1.0 and lim.w == 1.0
    v, _ = lim.limit(0.0, 0.0, 0.1)
    assert v == pytest.approx(0.8)  # braking at decel 2.0
    assert lim.limit(-1.0, 0.0, 10.0)[0] == 0.0  # no reverse by default
    lim.halt()
    assert (lim.v, lim.w) == (0.0, 0.0)


def test_cmd_vel_drive_publishes_cmdvel_and_dead_reckons():
    sent = []
    d = CmdVelDrive("r1", sent.append)
    d.send(0.5, 0.2, 0.1)
    d.stop()
    first, last = CmdVel.unpack(sent[0]), CmdVel.unpack(sent[1])
    assert (first.linear, first.angular, first.seq) == (0.5, 0.2, 1)
    assert (last.linear, last.angular, last.seq) == (0.0, 0.0, 2)
    assert d.odometry_m == pytest.approx(0.05) and d.yaw_rad == pytest.approx(0.02)


def test_twist_cdr_layout():
    b = twist_cdr(0.4, -0.3)
    assert len(b) == 52 and b[:4] == b"\x00\x01\x00\x00"
    assert struct.unpack("<6d", b[4:]) == (0.4, 0.0, 0.0, 0.0, 0.0, -0.3)


def test_loop_timer_stages_and_missed_deadline(caplog):
    t = [0.0]
    timer = LoopTimer(deadline_s=0.05, clock=lambda: t[0])
    for ms in (10, 80):
        with timer.stage("capture"):
            t[0] += 0.002
        with timer.stage("inference"):
            t[0] += ms / 1000
        timer.add("infer_model", ms)
        with caplog.at_level(logging.WARNING):
            stages = timer.end_iteration()
    assert stages["inference"] == pytest.approx(80.0)
    assert timer.missed == 1 and "missed its 50 ms deadline" in caplog.text
    s = timer.summary()
    assert s["capture"]["p50_ms"] == pytest.approx(2.0) and s["inference"]["max_ms"] == pytest.approx(80.0)
    assert s["total"]["n"] == 2


def test_shipped_edge_yaml_loads():
    cfg = C.load_edge_config(REPO / "deploy" / "config" / "edge.yaml")
    assert cfg.robot == "r1" and cfg.camera.type == "sim" and cfg.drive.type == "sim"
    assert cfg.perception.confidence == 0.6 and cfg.perception.window == 10
    assert cfg.safety.stale_frames == 3 and cfg.safety.teleop_timeout_s == 0.5
    assert cfg.offboard_link_policy == "stop"
    assert cfg.map.endswith("default.yaml")


@pytest.mark.parametrize("override, message", [
    ({"camera": {"type": "usb"}}, "edge.camera.type: unknown type 'usb'"),
    ({"safety": {"decel_mps2": -1}}, "edge.safety.decel_mps2: must be > 0"),
    ({"safety": {"decel_mps2": "fast"}}, "edge.safety.decel_mps2: expected a number"),
    ({"offboard_link_policy": "pray"}, "edge.offboard_link_policy: must be one of stop, finish_hallway"),
    ({"robot": "a/b"}, "bad robot name"),
    ({"perception": {"type": "network", "backend": "tpu"}}, "edge.perception.backend"),
    ({"drive": {"type": "zenoh", "decel_mps2": 0.5}}, "below safety.decel_mps2"),
    ({"sim": {"start": [1, 2.0]}}, "edge.sim.start"),
    ({"loop": {"rate_hz": 0}}, "edge.loop.rate_hz: must be > 0"),
    ({"camera": {"type": "v4l2", "convert": "magic"}}, "edge.camera.convert"),
    ({"drive": {"type": "ros2", "transport": "dds"}}, "edge.drive.transport: must be one of rmw_zenoh, bridge"),
    ({"drive": {"type": "ros2", "domain_id": 300}}, "edge.drive.domain_id: must be an integer 0..232"),
    ({"drive": {"type": "ros2", "namespace": "robot1"}}, "edge.drive.namespace: must be empty or like /robot1"),
    ({"drive": {"type": "ros2", "cmd_vel_topic": "cmd vel"}}, "edge.drive.cmd_vel_topic: must be a ROS name"),
    ({"drive": {"type": "ros2", "odom_topic": ""}}, "edge.drive.odom_topic: must be a ROS name"),
    ({"drive": {"type": "ros2", "cmd_vel_type": "Twist"}}, "edge.drive.cmd_vel_type: must be one of twist"),
    ({"drive": {"type": "ros2", "odom_hash": "none"}}, "edge.drive.odom_hash: must be one of exact, any"),
    ({"drive": {"type": "ros2", "odom_timeout_s": 0}}, "edge.drive.odom_timeout_s: must be > 0"),
    ({"drive": {"type": "ros2", "base_frame": ""}}, "edge.drive.base_frame: must be a frame id"),
    ({"drive": {"type": "ros2", "domain": 7}}, "edge.drive.domain: unknown key"),
])
def test_bad_config_is_one_line_naming_the_key(override, message):
    with pytest.raises(ConfigError) as exc:
        C.load_edge_config(None, override)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_overrides_merge_over_the_file(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text("edge:\n  robot: r7\n  safety: {decel_mps2: 0.8}\n")
    cfg = C.load_edge_config(path, {"zenoh": {"connect": ["tcp/127.0.0.1:1234"]}, "safety": {"latency_s": 0.1}})
    assert cfg.robot == "r7" and cfg.safety.decel_mps2 == 0.8 and cfg.safety.latency_s == 0.1
    assert cfg.zenoh.connect == ["tcp/127.0.0.1:1234"]


# --- the ROS 2 drive -------------------------------------------------------------------

TS = get_typestore(Stores.ROS2_JAZZY)


def _ros2_cfg(**fields) -> C.Ros2DriveConfig:
    return C.load_edge_config(None, {"drive": {"type": "ros2", **fields}}).drive


def test_ros2_drive_config_keys_and_domain_from_the_environment(monkeypatch):
    keys = ros2_keys(_ros2_cfg(domain_id=7, namespace="/robot1", cmd_vel_type="twist_stamped", odom_hash="any"))
    assert keys["cmd_vel"].startswith("7/robot1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_")
    assert keys["odom"] == "7/robot1/odom/nav_msgs::msg::dds_::Odometry_/*"
    assert ros2_keys(_ros2_cfg(transport="bridge", namespace="/robot1", pose_topic="")) == \
        {"cmd_vel": "robot1/cmd_vel", "odom": "robot1/odom", "scan": "robot1/scan"}
    monkeypatch.setenv("ROS_DOMAIN_ID", "12")
    assert _ros2_cfg().domain_id == 12 and ros2_keys(_ros2_cfg())["scan"].startswith("12/scan/")
    monkeypatch.setenv("ROS_DOMAIN_ID", "twelve")
    with pytest.raises(ConfigError, match="edge.drive.domain_id: is unset and ROS_DOMAIN_ID must be an integer"):
        _ros2_cfg()


class FakeBase:
    """The drive's two ends: what it publishes (decoded with rosbags) and a clock the test moves."""

    def __init__(self, **cfg):
        self.t = 100.0
        self.sent: list[tuple[str, object]] = []
        types = {"cmd_vel": ros2.TWIST_STAMPED if cfg.get("cmd_vel_type") == "twist_stamped" else ros2.TWIST,
                 "pose": ros2.POSE_COV, "scan": ros2.LASER_SCAN}
        self.drive = Ros2Drive(_ros2_cfg(**cfg), lambda name, data: self.sent.append(
            (name, TS.deserialize_cdr(data, types[name]))), clock=lambda: self.t, wall_ns=lambda: 1_000_000_000)

    def last(self, name):
        return [m for n, m in self.sent if n == name][-1]

    def odom(self, x, y, yaw):
        return self.drive.offer_odometry(ros2.encode_odometry(ros2.Odometry(x, y, yaw, 0.0, 0.0, 0, "odom", "base")))


def test_ros2_drive_publishes_twist_and_pose():
    base = FakeBase()
    base.drive.send(0.5, -0.2, 0.1)
    twist = base.last("cmd_vel")
    assert (twist.linear.x, twist.angular.z) == (0.5, -0.2)
    base.drive.stop()
    assert base.last("cmd_vel").linear.x == 0.0
    assert base.last("pose").header.frame_id == "odom"
    stamped = FakeBase(cmd_vel_type="twist_stamped", pose_topic="")
    stamped.drive.send(0.3, 0.1, 0.1)
    msg = stamped.last("cmd_vel")
    assert (msg.twist.linear.x, msg.header.frame_id, msg.header.stamp.sec) == (0.3, "base_link", 1)
    assert [n for n, _ in stamped.sent] == ["cmd_vel"]   # no pose topic: no pose


def test_ros2_drive_takes_the_bases_odometry_not_its_commands():
    base = FakeBase()
    base.drive.send(0.0, 0.0, 0.1)        # no reading yet: dead-reckoned (standing still)
    assert base.drive.dead_reckoning and base.drive.odometry_m == 0.0
    assert base.odom(5.0, -3.0, 0.5)     # a base whose odometry frame is offset from hallnav's zero
    for i in range(1, 11):
        base.odom(5.0 + 0.03 * i * math.cos(0.5), -3.0 + 0.03 * i * math.sin(0.5), 0.5 + 0.01 * i)
    base.drive.send(0.0, 0.0, 0.1)        # commanding nothing, yet the base moved (pushed, or it drove itself)
    d = base.drive
    assert not d.dead_reckoning and d.odometry_readings == 11
    assert d.odometry_m == pytest.approx(0.3)
    assert d.yaw_rad == pytest.approx(0.6) and d.pose[:2] == pytest.approx((5.0 + 0.3 * math.cos(0.5),
                                                                           -3.0 + 0.3 * math.sin(0.5)))
    pose = base.last("pose").pose.pose
    assert (pose.position.x, pose.position.y) == pytest.approx(d.pose[:2])
    assert 2 * math.atan2(pose.orientation.z, pose.orientation.w) == pytest.approx(0.6)


def test_ros2_drive_unwraps_heading_across_pi():
    base = FakeBase()
    for yaw in (3.0, -3.1, -2.9):          # +3.0 -> +3.18 -> +3.38 rad: the base's yaw wraps, ours does not
        base.odom(0.0, 0.0, yaw)
    base.drive.send(0.0, 0.0, 0.1)
    assert base.drive.yaw_rad == pytest.approx(-2.9 + 2 * math.pi)


def test_ros2_drive_says_when_no_odometry_comes_at_all(caplog):
    base = FakeBase(odom_timeout_s=0.5)
    with caplog.at_level(logging.WARNING):
        base.drive.send(0.5, 0.0, 0.1)         # at start: not yet a gap
        assert "no odometry" not in caplog.text
        base.t += 0.6
        base.drive.send(0.5, 0.0, 0.1)
    assert "no odometry on odom for 0.6 s" in caplog.text
    assert base.drive.dead_reckoning and base.drive.odometry_m == pytest.approx(0.1)


def test_ros2_drive_dead_reckons_while_odometry_is_stale_then_reanchors(caplog):
    base = FakeBase(odom_timeout_s=0.5)
    base.odom(1.0, 0.0, 0.0)
    base.drive.send(0.0, 0.0, 0.1)
    base.t += 1.0                          # the base goes quiet
    with caplog.at_level(logging.WARNING):
        base.drive.send(0.5, 0.0, 1.0)
        base.drive.send(0.5, 0.0, 1.0)
    assert base.drive.dead_reckoning and base.drive.odometry_m == pytest.approx(1.0)
    assert caplog.text.count("dead-reckoning from the commands") == 1
    base.odom(3.5, 0.0, 0.0)              # back, 2.5 m further on: the jump is not travel
    base.odom(3.6, 0.0, 0.0)
    base.drive.send(0.5, 0.0, 0.1)
    assert not base.drive.dead_reckoning
    assert base.drive.odometry_m == pytest.approx(1.1) and base.drive.pose[0] == pytest.approx(3.6)


def test_ros2_drive_counts_bad_odometry_and_never_raises(caplog):
    base = FakeBase()
    with caplog.at_level(logging.WARNING):
        assert not base.drive.offer_odometry(b"\x00\x01\x00\x00 not odometry")
        assert not base.drive.offer_odometry(ros2.encode_twist(1.0, 0.0))
    assert base.drive.bad_odometry == 2 and "bad odometry payload" in caplog.text
    assert base.odom(0.0, 0.0, 0.0) and base.drive.bad_odometry == 2


def test_ros2_drive_publishes_the_virtual_scan():
    base = FakeBase()
    bearing = np.linspace(1.1, -1.1, 64)
    rng = np.full(64, 8.0)
    rng[30:34] = 1.5
    hit = rng < 8.0
    base.drive.observe(Scan(bearing, rng, np.zeros((64, 2)), hit), 2_000_000_000, 8.0)
    scan = base.last("scan")
    assert len(scan.ranges) == 64 and scan.header.frame_id == "base_link" and scan.header.stamp.sec == 2
    assert scan.angle_min == pytest.approx(-1.1) and scan.angle_max == pytest.approx(1.1)
    assert np.isfinite(scan.ranges).sum() == 4 and np.nanmin(scan.ranges) == pytest.approx(1.5)
    quiet = FakeBase(scan_topic="")
    quiet.drive.observe(Scan(bearing, rng, np.zeros((64, 2)), hit), 0, 8.0)
    assert quiet.sent == []
