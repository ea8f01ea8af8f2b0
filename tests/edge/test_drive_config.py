"""Drive limits and backends, the loop timer, and the edge config (hallnav/edge/{drive,timing,config}.py)."""

from __future__ import annotations

import logging
import struct

import pytest

from hallnav.edge import config as C
from hallnav.edge.drive import CmdVelDrive, VelocityLimiter, twist_cdr
from hallnav.edge.timing import LoopTimer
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
