"""``hallnav edge --record-mcap FILE``: what the robot saw, predicted and did, as one MCAP file.

Channels (robot ``r``; ROS types as CDR with ros2msg schemas, hallnav's own as JSON with a JSON schema)::

    /r/camera/image/compressed  sensor_msgs/msg/CompressedImage   every frame the loop perceived (JPEG)
    /r/prediction               hallnav.Prediction (JSON)         the network's output after the filters
    /r/scan                     sensor_msgs/msg/LaserScan          the virtual scan from the driveable boundary
    /r/cmd_vel                  geometry_msgs/msg/TwistStamped     the command that left the loop
    /r/sim/pose                 geometry_msgs/msg/PoseStamped      sim only: the true pose (frame "map")
    /r/pose                     geometry_msgs/msg/PoseStamped      odometry (frame "odom"), where the loop gives it
    /tf                         tf2_msgs/msg/TFMessage             map (or odom) -> r/base_link, for the scan
    /r/event                    hallnav.Event (JSON)               every event, as the edge publishes it
    /r/status                   hallnav.EdgeStatus (JSON)          every status, as the edge publishes it

Frame-synchronous data comes through the loop's recorder seam, ``add(frame, perceived, command,
mode)`` (the same call ``--record DIR`` takes); events and statuses through ``tee(outbox)``, an
outbox that records and passes everything on. Log times are the frame's capture time (wall clock
ns) and the event's / status' own ``t_ns``.

The file's ``hallnav`` metadata record names the robot, the map (name and hash) and the camera
model, and the map itself is attached (``map.json``), so ``hallnav dataset import-mcap`` can turn
a recording back into a dataset. The file is ``FILE.part`` until the edge stops (SIGTERM closes
it cleanly); see hallnav/shared/mcaplog.py for what a crash leaves. A failed write (disk full)
stops the recording with one error in the log; the robot drives on.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared import messages as M
from hallnav.shared import ros2
from hallnav.shared.dataset import encode_jpeg
from hallnav.shared.mcaplog import McapLog

log = logging.getLogger(__name__)

FORMAT = "hallnav-mcap"
VERSION = 1
SCAN_BINS = 64

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}


def _nullable(schema: dict) -> dict:
    return {"anyOf": [schema, {"type": "null"}]}


PREDICTION_SCHEMA = {
    "title": "hallnav.Prediction", "type": "object",
    "description": "The edge's per-frame network output after its filters (DESIGN.md 'Messages').",
    "properties": {
        "robot": _STR, "seq": _INT, "t_capture_ns": _INT,
        "hallway": {**_INT, "description": "raw argmax directed hallway ID"},
        "hallway_conf": _NUM,
        "hallway_filtered": _nullable(_INT),
        "driveable": {"type": "array", "items": _NUM, "minItems": 64, "maxItems": 64,
                      "description": "per 10-px column, the driveable fraction of the image height"},
        "intersection": _NUM, "intersection_detected": {"type": "boolean"},
        "goal": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2},
        "goal_bearing": _NUM, "infer_ms": _NUM, "map": _STR,
    },
    "required": ["robot", "seq", "t_capture_ns", "hallway", "hallway_conf", "driveable", "intersection", "goal"],
}
EVENT_SCHEMA = {
    "title": "hallnav.Event", "type": "object",
    "properties": {"v": _INT, "robot": _STR, "t_ns": _INT, "kind": {"type": "string", "enum": list(M.EVENT_KINDS)},
                   "detail": _STR, "mission": _nullable(_STR), "hallway": _nullable(_INT), "seq": _INT,
                   "boot": _INT},
    "required": ["robot", "t_ns", "kind"],
}
STATUS_SCHEMA = {
    "title": "hallnav.EdgeStatus", "type": "object",
    "properties": {"v": _INT, "robot": _STR, "t_ns": _INT, "mode": _STR, "safety": _STR, "safety_reason": _STR,
                   "v_cmd": _NUM, "w_cmd": _NUM, "mission": _nullable(_STR), "route_step": _nullable(_INT),
                   "hallway": _nullable(_INT), "frame_hz": _NUM, "infer_ms": _NUM, "e2e_ms": _NUM, "drops": _INT,
                   "map": _STR, "model": _STR, "odometry_m": _NUM, "bad_commands": _INT},
    "required": ["robot", "t_ns", "mode", "safety"],
}


def topics(robot: str) -> dict[str, str]:
    """What each channel is called for ``robot`` (the names in the module docstring)."""
    return {"image": f"/{robot}/camera/image/compressed", "prediction": f"/{robot}/prediction",
            "scan": f"/{robot}/scan", "cmd_vel": f"/{robot}/cmd_vel", "sim_pose": f"/{robot}/sim/pose",
            "pose": f"/{robot}/pose", "tf": "/tf", "event": f"/{robot}/event", "status": f"/{robot}/status"}


class _Tee:
    """An outbox that records events and statuses and passes everything on."""

    def __init__(self, recorder: McapRecorder, inner: Any) -> None:
        self.recorder, self.inner = recorder, inner

    def prediction(self, msg: M.Prediction) -> None:
        self.inner.prediction(msg)

    def status(self, msg: M.EdgeStatus) -> None:
        self.recorder.status(msg)
        self.inner.status(msg)

    def event(self, msg: M.Event) -> None:
        self.recorder.event(msg)
        self.inner.event(msg)

    def __getattr__(self, name: str) -> Any:   # undeclare() and the like belong to the real outbox
        return getattr(self.inner, name)


class McapRecorder:
    """Writes one robot's run into an MCAP file; every method is a no-op once recording has failed."""

    def __init__(self, path: str | Path, map_: Any, camera_model: Any, robot: str, jpeg_quality: int = 90,
                 max_range_m: float = 8.0) -> None:
        self.robot = robot
        self.topics = topics(robot)
        self.quality = int(jpeg_quality)
        self.max_range_m = float(max_range_m)
        self.map_hash = map_.hash
        self.base = f"{robot}/base_link"
        self.out = McapLog(path)
        self.path = self.out.path
        self.failed: str | None = None
        self._sim_pose = False
        camera = camera_model.to_dict() if hasattr(camera_model, "to_dict") else camera_model
        self.out.metadata("hallnav", {"format": FORMAT, "version": str(VERSION), "robot": robot, "map": map_.name,
                                      "map_hash": map_.hash, "camera": json.dumps(camera),
                                      "started_ns": str(time.time_ns())})
        self.out.attachment("map.json", "application/json", json.dumps(map_.to_dict()).encode())
        t = self.topics
        self.ch = {
            "image": self.out.ros2_channel(t["image"], "sensor_msgs/msg/CompressedImage"),
            "prediction": self.out.json_channel(t["prediction"], "hallnav.Prediction", PREDICTION_SCHEMA),
            "scan": self.out.ros2_channel(t["scan"], "sensor_msgs/msg/LaserScan"),
            "cmd_vel": self.out.ros2_channel(t["cmd_vel"], "geometry_msgs/msg/TwistStamped"),
            "event": self.out.json_channel(t["event"], "hallnav.Event", EVENT_SCHEMA),
            "status": self.out.json_channel(t["status"], "hallnav.EdgeStatus", STATUS_SCHEMA),
        }

    # -- the loop's recorder seam -------------------------------------------------------------------------

    def add(self, frame, perceived, command: tuple[float, float], mode: str) -> None:
        """One loop iteration that got a frame: the frame, what perception made of it, the command."""
        if self.failed:
            return
        t = int(frame.t_capture_ns)
        self._guard(self._add, frame, perceived, command, t)

    def _add(self, frame, perceived, command: tuple[float, float], t: int) -> None:
        self.frame(t, encode_jpeg(frame.rgb, self.quality))
        if frame.pose is not None:
            x, y, theta = (float(v) for v in frame.pose[:3])
            self._pose("sim_pose", t, x, y, theta, "map")
            self._sim_pose = True
        if perceived is not None:
            self.prediction(t, perceived)
            s = perceived.scan
            self.scan(t, s.bearing, s.range, s.hit)
        self.command(t, float(command[0]), float(command[1]))

    # -- one message each -----------------------------------------------------------------------------------

    def frame(self, t_ns: int, jpeg: bytes) -> None:
        msg = ros2.types()["sensor_msgs/msg/CompressedImage"](header=ros2.header(t_ns, f"{self.robot}/camera"),
                                                              format="jpeg", data=np.frombuffer(jpeg, dtype=np.uint8))
        self.out.write_ros2(self.ch["image"], t_ns, msg)

    def prediction(self, t_ns: int, p: Any) -> None:
        """A ``Perceived`` (edge/perception.py), in the Prediction message's names."""
        self.out.write_json(self.ch["prediction"], t_ns, {
            "robot": self.robot, "seq": int(p.seq), "t_capture_ns": int(p.t_capture_ns), "hallway": int(p.hallway),
            "hallway_conf": round(float(p.hallway_conf), 5), "hallway_filtered": p.hallway_filtered,
            "driveable": [round(float(d), 5) for d in p.driveable], "intersection": round(float(p.intersection), 5),
            "intersection_detected": bool(p.intersection_detected), "goal": [round(float(g), 5) for g in p.goal],
            "goal_bearing": round(float(p.goal_bearing), 5), "infer_ms": round(float(p.infer_ms), 3),
            "map": self.map_hash})

    def scan(self, t_ns: int, bearing, ranges, hit=None) -> None:
        """The virtual scan on ``SCAN_BINS`` evenly spaced beams (``ros2.laserscan_ranges``): the
        boundary's columns are not evenly spaced in bearing (perspective). Without ``hit``, every
        finite range is a return; a beam with none is inf (ROS: no return)."""
        ranges = np.asarray(ranges, dtype=float)
        real = np.isfinite(ranges) if hit is None else (np.asarray(hit, dtype=bool) & np.isfinite(ranges))
        lo, hi, inc, out = ros2.laserscan_ranges(bearing, ranges, real, SCAN_BINS)
        msg = ros2.types()[ros2.LASER_SCAN](header=ros2.header(t_ns, self.base),
                                            angle_min=lo, angle_max=hi, angle_increment=inc,
                                            time_increment=0.0, scan_time=0.0, range_min=0.0,
                                            range_max=self.max_range_m, ranges=out,
                                            intensities=np.zeros(0, dtype=np.float32))
        self.out.write_ros2(self.ch["scan"], t_ns, msg)

    def command(self, t_ns: int, v: float, w: float) -> None:
        self.out.write_ros2(self.ch["cmd_vel"], t_ns, ros2.twist_stamped(v, w, t_ns, self.base))

    def pose(self, t_ns: int, x: float, y: float, theta: float) -> None:
        """The odometry pose (frame "odom"); the loop's drive knows it."""
        if not self.failed:
            self._guard(self._pose, "pose", int(t_ns), float(x), float(y), float(theta), "odom")

    def _pose(self, which: str, t_ns: int, x: float, y: float, theta: float, frame_id: str) -> None:
        T = ros2.types()
        qx, qy, qz, qw = ros2.quaternion_from_yaw(theta)
        q = T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
        msg = T["geometry_msgs/msg/PoseStamped"](
            header=ros2.header(t_ns, frame_id),
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q))
        if which not in self.ch:
            self.ch[which] = self.out.ros2_channel(self.topics[which], "geometry_msgs/msg/PoseStamped")
        self.out.write_ros2(self.ch[which], t_ns, msg)
        if which == "sim_pose" or not self._sim_pose:   # one parent for base_link: the sim's map, else odom
            tf = T["geometry_msgs/msg/TransformStamped"](
                header=ros2.header(t_ns, frame_id), child_frame_id=self.base,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0), rotation=q))
            if "tf" not in self.ch:
                self.ch["tf"] = self.out.ros2_channel(self.topics["tf"], "tf2_msgs/msg/TFMessage")
            self.out.write_ros2(self.ch["tf"], t_ns, T["tf2_msgs/msg/TFMessage"](transforms=[tf]))

    def event(self, msg: M.Event) -> None:
        if not self.failed:
            self._guard(self.out.write_json, self.ch["event"], int(msg.t_ns), msg.to_dict())

    def status(self, msg: M.EdgeStatus) -> None:
        if not self.failed:
            self._guard(self.out.write_json, self.ch["status"], int(msg.t_ns), msg.to_dict())

    def tee(self, outbox: Any) -> _Tee:
        """``outbox`` with events and statuses recorded on their way out."""
        return _Tee(self, outbox)

    # -- lifecycle ---------------------------------------------------------------------------------------------

    def _guard(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:   # a recording must never stop the robot: log once, stop recording
            self.failed = f"{type(exc).__name__}: {exc}"
            log.error("MCAP recording %s stopped: %s (what was written stays in %s)", self.path, self.failed,
                      self.out.part)
            self.out.abort()

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.out.counts)

    def close(self) -> Path:
        """Finish the file (summary, index) and rename it into place; a failed recording stays ``.part``."""
        if self.failed:
            return self.out.part
        path = self.out.close()
        log.info("MCAP recording %s: %s", path, ", ".join(f"{k} {v}" for k, v in self.out.counts.items() if v))
        return path
