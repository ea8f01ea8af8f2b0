"""A scripted world for node tests: perception that follows the robot's own odometry.

Not a mock of anything networked: the node under test runs its real loop, real
Zenoh session, real camera thread (synthetic frames) and the real CmdVel drive;
only "what the network would say" is scripted, from the drive's dead-reckoned
odometry, so that a route on the small test map (hallway 1, left turn into 3)
plays out: hallway 1 with a clear view, an intersection after ``leg_m``, and
hallway 3 once the robot has turned ``turn_deg`` in place. ``stall`` makes
inference hang, like a wedged accelerator.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from hallnav.edge import config as C
from hallnav.edge.build import Parts, make_drive
from hallnav.edge.camera import SyntheticCamera
from hallnav.edge.perception import OracleRaw


class ScriptedPerception:
    model_hash = "scripted"
    name = "scripted"

    def __init__(self, leg_m: float = 1e9, turn_deg: float = 80.0) -> None:
        self.drive = None
        self.leg_m = leg_m
        self.turn_deg = turn_deg
        self.stalled = threading.Event()
        self.unstalled = threading.Event()
        self.calls = 0

    def stall(self) -> None:
        self.unstalled.clear()
        self.stalled.set()

    def unstall(self) -> None:
        self.stalled.clear()
        self.unstalled.set()

    def infer(self, frame):
        self.calls += 1
        if self.stalled.is_set():
            self.unstalled.wait(30.0)
        odom = self.drive.odometry_m if self.drive else 0.0
        yaw = self.drive.yaw_rad if self.drive else 0.0
        probs = np.zeros(64, np.float32)
        turned = abs(yaw) >= math.radians(self.turn_deg)
        probs[3 if turned else 1] = 0.97
        probs[0] = 0.03
        at_end = odom >= self.leg_m and not turned
        return OracleRaw(probs, np.full(64, 0.95, np.float32), 0.95 if at_end else 0.02,
                         np.array([0.5, 0.4], np.float32)), 1.0


def scripted_config(port: int, **sections) -> C.EdgeConfig:
    """An edge config for a node on the loopback hub at ``port``: synthetic camera, CmdVel drive."""
    from hallnav.shared.config import build

    data = {
        "robot": "r1",
        "zenoh": {"mode": "client", "connect": [f"tcp/127.0.0.1:{port}"]},
        "camera": {"type": "synthetic", "fps": 30, "uyvy": False},
        "perception": {"type": "network", "model": "unused.pt"},
        "drive": {"type": "zenoh"},
        "sim": {"lockstep": False},
        "loop": {"rate_hz": 10},
    }
    data.update(sections)
    return build(C.EdgeConfig, data, "edge")


def scripted_factory(perception: ScriptedPerception, fps: float = 30.0):
    """A parts factory for EdgeNode: synthetic camera, scripted perception, the real drive of the config."""

    def make(cfg, map_, publish_cmd_vel=None, publish_ros2=None):
        camera = SyntheticCamera(fps=fps, uyvy=False)
        drive = make_drive(cfg, publish_cmd_vel=publish_cmd_vel, publish_ros2=publish_ros2)
        perception.drive = drive
        return Parts(None, camera, perception, drive, perception.model_hash)

    return make


def wait_until(predicate, timeout: float = 5.0, what: str = "condition"):
    """Poll ``predicate`` until it returns something truthy (returned), or fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
