"""rmw_zenoh keys, attachment and the rosbags CDR codec (hallnav/shared/ros2.py), checked independently.

Expected keys are written out by hand from rmw_zenoh's design document
(``<domain>/<fq topic>/<pkg>::msg::dds_::<Type>_/RIHS01_<hash>``); messages
are built and read back with rosbags directly, not through the module.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from hallnav.shared import ros2

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
# From rmw_zenoh's design document (its example keys: cmd_vel's Twist, chatter's String).
DOC_TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
DOC_STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_type_hashes_are_rep2011_as_rmw_zenoh_prints_them():
    assert ros2.KNOWN_RIHS01[ros2.TWIST] == DOC_TWIST_HASH
    assert ros2.type_hash("std_msgs/msg/String") == DOC_STRING_HASH   # the hash function, on a type not in the table
    for msgtype, known in ros2.KNOWN_RIHS01.items():
        assert ros2.type_hash(msgtype) == known == TS.hash_rihs01(msgtype), msgtype
        assert len(known) == len("RIHS01_") + 64


def test_keys_for_domain_7_namespace_robot1():
    assert ros2.topic_key(7, "/robot1", "cmd_vel", ros2.TWIST) == \
        f"7/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{DOC_TWIST_HASH}"
    assert ros2.topic_key(7, "/robot1", "odom", ros2.ODOMETRY).startswith(
        "7/robot1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7")
    assert ros2.topic_key(7, "/robot1", "scan", ros2.LASER_SCAN).startswith(
        "7/robot1/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c19139")
    assert ros2.topic_key(7, "/robot1", "pose", ros2.POSE_COV).startswith(
        "7/robot1/pose/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/")
    assert ros2.topic_key(0, "", "chatter", "std_msgs/msg/String") == \
        f"0/chatter/std_msgs::msg::dds_::String_/{DOC_STRING_HASH}"
    # ROS name resolution: an absolute topic ignores the namespace; nested namespaces and topics keep their slashes
    assert ros2.topic_key(7, "/robot1", "/odom", ros2.ODOMETRY, "*") == "7/odom/nav_msgs::msg::dds_::Odometry_/*"
    assert ros2.topic_key(3, "/fleet/r2", "base/cmd_vel", ros2.TWIST_STAMPED).startswith(
        "3/fleet/r2/base/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f")
    assert ros2.bridge_key("/robot1", "cmd_vel") == "robot1/cmd_vel"
    assert ros2.bridge_key("", "/odom") == "odom"


@pytest.mark.parametrize("call, message", [
    (lambda: ros2.topic_key(233, "", "cmd_vel", ros2.TWIST), "domain_id must be an integer 0..232"),
    (lambda: ros2.topic_key(0, "robot1", "cmd_vel", ros2.TWIST), "namespace must be empty or like /robot1"),
    (lambda: ros2.topic_key(0, "/robot1/", "cmd_vel", ros2.TWIST), "namespace"),
    (lambda: ros2.topic_key(0, "/1robot", "cmd_vel", ros2.TWIST), "namespace"),
    (lambda: ros2.topic_key(0, "", "~/cmd_vel", ros2.TWIST), "topic must be a ROS name"),
    (lambda: ros2.topic_key(0, "", "cmd//vel", ros2.TWIST), "topic must be a ROS name"),
    (lambda: ros2.topic_key(0, "", "", ros2.TWIST), "topic must be a ROS name"),
])
def test_bad_names_are_one_line(call, message):
    with pytest.raises(ValueError) as exc:
        call()
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_domain_from_the_environment():
    assert ros2.domain_from_env({}) == 0
    assert ros2.domain_from_env({"ROS_DOMAIN_ID": " 42 "}) == 42
    for bad in ("-1", "x", "300"):
        with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer"):
            ros2.domain_from_env({"ROS_DOMAIN_ID": bad})


def test_attachment_is_zenohs_own_serialization_of_seq_time_gid():
    import zenoh.ext as zx

    gid = bytes(range(16))
    ours = ros2.encode_attachment(5, 1_700_000_000_123_456_789, gid)
    assert ours == zx.z_serialize((zx.Int64(5), zx.Int64(1_700_000_000_123_456_789), gid)).to_bytes()
    assert len(ours) == 33
    assert ros2.decode_attachment(ours) == ros2.Attachment(5, 1_700_000_000_123_456_789, gid)
    counter = ros2.AttachmentCounter()
    a, b = ros2.decode_attachment(counter.next(10)), ros2.decode_attachment(counter.next(20))
    assert (a.sequence_number, b.sequence_number, a.source_timestamp_ns) == (1, 2, 10)
    assert a.source_gid == b.source_gid != ros2.AttachmentCounter().gid   # one GID per publisher
    with pytest.raises(ros2.Ros2DecodeError, match="attachment: expected 33 bytes"):
        ros2.decode_attachment(ours[:-1])
    with pytest.raises(ValueError, match="16 bytes"):
        ros2.encode_attachment(1, 1, b"short")


def test_twist_and_twist_stamped_read_back_with_rosbags():
    twist = TS.deserialize_cdr(ros2.encode_twist(0.4, -0.3), ros2.TWIST)
    assert (twist.linear.x, twist.linear.y, twist.angular.z, twist.angular.x) == (0.4, 0.0, -0.3, 0.0)
    data = ros2.encode_twist_stamped(0.5, 0.1, 1_700_000_001_250_000_000, "base_link")
    stamped = TS.deserialize_cdr(data, ros2.TWIST_STAMPED)
    assert (stamped.twist.linear.x, stamped.twist.angular.z) == (0.5, 0.1)
    assert (stamped.header.stamp.sec, stamped.header.stamp.nanosec, stamped.header.frame_id) == \
        (1_700_000_001, 250_000_000, "base_link")
    assert data[:4] == b"\x00\x01\x00\x00"   # CDR little-endian encapsulation header


def test_pose_reads_back_with_heading_and_the_documented_covariance():
    msg = TS.deserialize_cdr(ros2.encode_pose(5.0, -3.0, 2.5, 123, "odom"), ros2.POSE_COV)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (p.x, p.y, p.z, msg.header.frame_id) == (5.0, -3.0, 0.0, "odom")
    assert math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2)) == pytest.approx(2.5)
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)
    assert cov[0, 0] == cov[1, 1] == pytest.approx(ros2.POSE_STD_XY_M ** 2)
    assert cov[5, 5] == pytest.approx(ros2.POSE_STD_YAW_RAD ** 2) and cov[2, 2] == 0.0


def test_laserscan_beams_are_even_and_keep_the_nearest_obstacle():
    bearing = np.array([0.9, 0.5, 0.31, 0.29, -0.1, -0.9])   # image left to right: bearings fall
    rng = np.array([8.0, 2.0, 1.5, 1.2, 3.0, 8.0])
    hit = np.array([False, True, True, True, True, False])
    lo, hi, inc, ranges = ros2.laserscan_ranges(bearing, rng, hit, beams=10)
    assert (lo, hi, inc) == pytest.approx((-0.9, 0.9, 0.2))
    expected = np.full(10, np.inf)
    expected[4], expected[6], expected[7] = 3.0, 1.2, 2.0   # -0.1 -> beam 4; 0.29, 0.31 -> beam 6 (nearest); 0.5 -> 7
    np.testing.assert_allclose(ranges, expected)
    msg = TS.deserialize_cdr(ros2.encode_laserscan(bearing, rng, hit, 7, "base_link", 8.0), ros2.LASER_SCAN)
    assert len(msg.ranges) == 6 and msg.range_max == 8.0 and msg.header.frame_id == "base_link"
    assert msg.angle_min == pytest.approx(-0.9) and msg.angle_increment == pytest.approx(0.36)
    assert np.isinf(msg.ranges[0]) and np.isinf(msg.ranges[-1]) and msg.ranges[2] == pytest.approx(3.0)


def _rosbags_odometry(x, y, yaw, v=0.0, w=0.0):
    V, P, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    pose = T["geometry_msgs/msg/Pose"](position=P(x=x, y=y, z=0.0),
                                       orientation=Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
    twist = T["geometry_msgs/msg/Twist"](linear=V(x=v, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=w))
    msg = T[ros2.ODOMETRY](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=12, nanosec=5), frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
    return bytes(TS.serialize_cdr(msg, ros2.ODOMETRY))


def test_odometry_decodes_from_rosbags_and_round_trips():
    odom = ros2.decode_odometry(_rosbags_odometry(1.5, -2.0, -3.0, v=0.3, w=0.2))
    assert (odom.x, odom.y, odom.v, odom.w) == (1.5, -2.0, 0.3, 0.2)
    assert odom.yaw == pytest.approx(-3.0) and odom.t_ns == 12_000_000_005
    assert (odom.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert ros2.decode_odometry(ros2.encode_odometry(odom)) == odom


def test_generic_serialize_is_rosbags_cdr():
    msg = T["std_msgs/msg/String"](data="hallnav")
    data = ros2.serialize("std_msgs/msg/String", msg)
    assert data == bytes(TS.serialize_cdr(msg, "std_msgs/msg/String"))
    assert ros2.deserialize("std_msgs/msg/String", data).data == "hallnav"
    schema = ros2.message_definition(ros2.TWIST)
    assert schema.startswith("geometry_msgs/Vector3 linear\n") and "MSG: geometry_msgs/Vector3" in schema


@pytest.mark.parametrize("payload, message", [
    (b"", "not a CDR message"),
    (b"\x00\x01\x00\x00garbage", "not a CDR message"),
    (ros2.encode_twist(0.1, 0.2), "not a CDR message"),                     # the wrong type
    (_rosbags_odometry(1.0, 2.0, 0.0) + b"\x00" * 8, "not a CDR message"),   # trailing bytes
    (_rosbags_odometry(math.nan, 2.0, 0.0), "not finite"),
])
def test_bad_odometry_is_one_line(payload, message):
    with pytest.raises(ros2.Ros2DecodeError) as exc:
        ros2.decode_odometry(payload)
    assert message in str(exc.value) and ros2.ODOMETRY in str(exc.value) and "\n" not in str(exc.value)


def test_zero_quaternion_is_refused():
    msg = TS.deserialize_cdr(_rosbags_odometry(0.0, 0.0, 0.0), ros2.ODOMETRY)
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(ros2.Ros2DecodeError, match="zero quaternion"):
        ros2.decode_odometry(bytes(TS.serialize_cdr(msg, ros2.ODOMETRY)))
