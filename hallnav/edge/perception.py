"""From one camera frame to what control needs: filtered localisation, scan, goal.

Three parts, in the order the loop runs them:

* sources -- ``NetworkPerception`` (the shipped model through
  hallnav.edge.inference) and ``SimOraclePerception`` (the simulator's
  ground-truth labels; a TEST/DEV TOOL ONLY, for exercising control and safety
  without the network -- never what acceptance runs). Both return a
  ``RawPrediction``.
* filters (pure) -- the confidence gate and the mode of the last N confident
  localisations (paper A §3.1), and a debounced intersection detector.
* projection (pure) -- the 64 driveable-boundary points through the ground
  homography into a virtual laser scan, and the goal point as a bearing
  (paper A §3.2, §5). Column k's boundary pixel is ``u = 10k + 5``,
  ``v = 360 * (1 - fraction)``.

``InferenceWorker`` runs a source on its own thread in real-time mode, so that
a hung inference is a stale-perception stop, not a hung loop.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from hallnav.edge.guide.detect import decode, walkable_points
from hallnav.edge.guide.steps import NamedObstacle
from hallnav.shared.camera import CameraModel
from hallnav.shared.contract import COLUMN_WIDTH_PX, NUM_COLUMNS, NUM_HALLWAY_CLASSES

# --- filters --------------------------------------------------------------------


class LocalisationFilter:
    """Confidence gate + mode of the last ``window`` confident hallway IDs."""

    def __init__(self, confidence: float = 0.6, window: int = 10) -> None:
        self.confidence = confidence
        self.history: deque[int] = deque(maxlen=window)
        self._mode: tuple[int | None] | None = None  # the mode of the history as it is; None: work it out

    def update(self, probs: np.ndarray) -> tuple[int, float, int | None]:
        """(raw argmax ID, its probability, filtered ID or None)."""
        probs = np.asarray(probs, dtype=float).reshape(-1)
        raw = int(probs.argmax())
        conf = clip_unit(float(probs[raw]))
        if conf >= self.confidence and raw >= 1:
            self.history.append(raw)
            self._mode = None
        return raw, conf, self.filtered

    @property
    def filtered(self) -> int | None:
        """The mode; a tie goes to the ID seen most recently (worked out once per change, read several
        times a frame)."""
        if self._mode is None:
            self._mode = (self._mode_of_history(),)
        return self._mode[0]

    def _mode_of_history(self) -> int | None:
        if not self.history:
            return None
        counts = Counter(self.history)
        best = max(counts.values())
        for hid in reversed(self.history):
            if counts[hid] == best:
                return hid
        return None  # unreachable

    def recent(self, n: int) -> list[int]:
        """The last ``n`` confident IDs, oldest first."""
        return list(self.history)[-n:]

    def reset(self) -> None:
        self.history.clear()
        self._mode = None


def clip_unit(x: float) -> float:
    """``float(np.clip(x, 0.0, 1.0))`` for one number, without numpy's call overhead (NaN stays NaN and
    -0.0 stays -0.0, as there)."""
    return min(max(x, 0.0), 1.0)


class IntersectionFilter:
    """An intersection is detected after ``frames`` consecutive frames above ``threshold``."""

    def __init__(self, threshold: float = 0.5, frames: int = 2) -> None:
        self.threshold = threshold
        self.frames = frames
        self.run = 0

    def update(self, probability: float) -> bool:
        self.run = self.run + 1 if probability >= self.threshold else 0
        return self.run >= self.frames

    @property
    def detected(self) -> bool:
        return self.run >= self.frames

    def reset(self) -> None:
        self.run = 0


# --- projection -----------------------------------------------------------------


@dataclass
class Scan:
    """A virtual laser scan from the driveable boundary, robot frame (x fwd, y left)."""

    bearing: np.ndarray  # (64,) rad, + = left
    range: np.ndarray  # (64,) m; max_range where the column is free to the horizon
    xy: np.ndarray  # (64, 2) boundary points on the floor
    hit: np.ndarray  # (64,) bool: a real boundary (obstacle) inside max_range

    @property
    def obstacles(self) -> np.ndarray:
        """(k, 2) the boundary points that are obstacles."""
        return self.xy[self.hit]


class Projector:
    """Driveable boundary -> ground points -> scan, and goal pixel -> bearing.

    The camera's matrices are worked out once here: ``CameraModel`` builds
    them on every call, which was most of this per-frame step. The rays are
    the same products as ``CameraModel.pixel_rays`` and ``pixel_to_ground``.
    """

    def __init__(self, camera: CameraModel, max_range_m: float = 8.0) -> None:
        self.camera = camera
        self.max_range_m = max_range_m
        scale = camera.width / (NUM_COLUMNS * COLUMN_WIDTH_PX)
        self.u = (np.arange(NUM_COLUMNS) * COLUMN_WIDTH_PX + COLUMN_WIDTH_PX / 2.0) * scale
        self._K = camera.intrinsics()
        self._RT = camera.rotation_cam_to_robot().T
        rays = camera.pixel_rays(self.u, np.full(NUM_COLUMNS, camera.height / 2.0))
        self.column_bearing = np.arctan2(rays[:, 1], rays[:, 0])

    def _rays(self, u, v) -> np.ndarray:
        K = self._K
        u = np.asarray(u, dtype=float)
        dc = np.empty(u.shape + (3,))  # filled in place: np.stack and np.ones_like cost more than the maths
        dc[..., 0] = (u - K[0, 2]) / K[0, 0]
        dc[..., 1] = (np.asarray(v, dtype=float) - K[1, 2]) / K[1, 1]
        dc[..., 2] = 1.0
        return dc @ self._RT

    def scan(self, fractions: np.ndarray) -> Scan:
        f = np.clip(np.asarray(fractions, dtype=float).reshape(-1), 0.0, 1.0)
        if f.size != NUM_COLUMNS:
            raise ValueError(f"driveable boundary has {f.size} columns, expected {NUM_COLUMNS}")
        v = self.camera.height * (1.0 - f)
        d = self._rays(self.u, v)  # then the floor point, as CameraModel.pixel_to_ground
        dz = d[..., 2]
        down = dz < -1e-9  # the ray meets the floor; elsewhere NaN
        t = np.divide(self.camera.mount_height_m, -dz, out=np.full_like(dz, np.nan), where=down)
        x = self.camera.forward_offset_m + t * d[..., 0]
        y = t * d[..., 1]
        r = np.hypot(x, y)
        hit = np.isfinite(r) & (r < self.max_range_m)
        bearing = np.where(np.isfinite(r), np.arctan2(y, x), self.column_bearing)
        rng = np.where(hit, r, self.max_range_m)
        xy = np.empty((f.size, 2))
        xy[:, 0] = rng * np.cos(bearing)
        xy[:, 1] = rng * np.sin(bearing)
        return Scan(bearing, rng, xy, hit)

    def ground(self, u: float, v: float) -> tuple[float, float] | None:
        """The robot-frame floor point (x, y) of image pixel (u, v); None above the horizon."""
        d = self._rays(u, v)
        if d[2] >= -1e-9:
            return None
        t = self.camera.mount_height_m / -d[2]
        return self.camera.forward_offset_m + t * d[0], t * d[1]

    def goal_bearing(self, goal: np.ndarray) -> float:
        """Bearing (rad, + = left) of the goal point given normalised (x, y) in the image."""
        gx, gy = float(goal[0]), float(goal[1])
        u = gx * self.camera.width - 0.5
        v = gy * self.camera.height - 0.5
        d = self._rays(u, v)
        return float(math.atan2(d[1], d[0]))


# --- what the loop hands to control -----------------------------------------------


@dataclass
class Perceived:
    """One frame after filters and projection."""

    seq: int
    t_capture_ns: int
    hallway: int
    hallway_conf: float
    hallway_filtered: int | None
    driveable: np.ndarray
    intersection: float
    intersection_detected: bool
    goal: np.ndarray
    goal_bearing: float
    scan: Scan
    infer_ms: float
    at: float  # loop clock when it became available (s)
    objects: tuple = ()  # named obstacles (hallnav.edge.guide.steps.NamedObstacle) where the source names them
    walkable_xy: np.ndarray | None = None  # (W, 2) where the floor ends, from the walkable segmentation, if any


class PerceptionPipeline:
    """Filters + projection around any source's RawPrediction."""

    def __init__(self, camera: CameraModel, confidence: float = 0.6, window: int = 10,
                 intersection_threshold: float = 0.5, intersection_frames: int = 2,
                 max_range_m: float = 8.0, guide: bool = False) -> None:
        self.localisation = LocalisationFilter(confidence, window)
        self.intersection = IntersectionFilter(intersection_threshold, intersection_frames)
        self.projector = Projector(camera, max_range_m)
        self.detect_threshold = 0.3   # a detector's centre heatmap peak counts from this probability
        self.guide = guide            # decode the guide heads' outputs (~1 ms a frame) only for guide mode

    def process(self, raw, seq: int, t_capture_ns: int, infer_ms: float, at: float) -> Perceived:
        hallway, conf, filtered = self.localisation.update(raw.hallway_probs)
        p_int = clip_unit(float(raw.intersection))
        detected = self.intersection.update(p_int)
        driveable = np.clip(np.asarray(raw.driveable, dtype=float), 0.0, 1.0)
        goal = np.clip(np.asarray(raw.goal, dtype=float), 0.0, 1.0)
        objects, walkable_xy = tuple(getattr(raw, "objects", ())), None
        if self.guide and getattr(raw, "objects_heat", None) is not None:   # the network's guide heads
            objects = self.named_obstacles(raw.objects_heat, raw.objects_box)
        if self.guide and getattr(raw, "walkable", None) is not None:
            walkable_xy = walkable_points(raw.walkable, self.projector)
        return Perceived(seq, t_capture_ns, hallway, conf, filtered, driveable, p_int, detected, goal,
                         self.projector.goal_bearing(goal), self.projector.scan(driveable), infer_ms, at,
                         objects, walkable_xy)

    def named_obstacles(self, heat: np.ndarray, box: np.ndarray) -> tuple:
        """The detector's objects where they stand on the floor (the foot of each box, through the homography)."""
        out = []
        for d in decode(heat, box, self.detect_threshold):
            ground = self.projector.ground(*d.foot)
            if ground is not None:
                out.append(NamedObstacle(d.name, *ground))
        return tuple(out)


# --- sources -------------------------------------------------------------------------


class NetworkPerception:
    """The shipped network; ``infer(frame) -> (RawPrediction, ms)``."""

    def __init__(self, model_path: str, map_hash: str | None = None, threads: int = 0):
        from hallnav.edge.inference import PerceptionModel

        self.model = PerceptionModel.load(model_path, expect_map_hash=map_hash, threads=threads or None)
        self.model_hash = str(self.model.meta.get("model_hash", "unknown"))[:16]
        self.name = f"network:{self.model.backend}"

    def infer(self, frame) -> tuple[object, float]:
        t0 = time.perf_counter()
        raw = self.model.infer(frame.rgb)
        return raw, (time.perf_counter() - t0) * 1000.0


@dataclass
class OracleRaw:
    """A RawPrediction built from ground-truth labels."""

    hallway_probs: np.ndarray
    driveable: np.ndarray
    intersection: float
    goal: np.ndarray
    objects: tuple = ()   # the simulator's obstacles in view, named (what a detector would report)


class SimOraclePerception:
    """TEST/DEV TOOL ONLY: the simulator's labels as if the network had predicted them perfectly.

    Inside an intersection square the simulator labels no hallway; a network
    looking down a hallway from there still recognises it, so the oracle
    answers the hallway leaving that intersection within 30 degrees of the
    robot's heading (that is what ends an in-place turn).
    """

    model_hash = "sim-oracle"
    name = "sim_oracle"

    def __init__(self, map_=None) -> None:
        self.map = map_

    def infer(self, frame) -> tuple[OracleRaw, float]:
        labels = getattr(frame, "labels", None)
        if labels is None:
            raise ValueError("sim_oracle perception needs the sim camera (frames without labels)")
        probs = np.zeros(NUM_HALLWAY_CLASSES, dtype=np.float32)
        hallway = _label(labels, "hallway")
        if hallway is None:
            hallway = self._facing(frame)
        if hallway is not None and 1 <= int(hallway) < NUM_HALLWAY_CLASSES:
            probs[int(hallway)] = 1.0
        else:
            probs[0] = 1.0  # "no hallway": gated out by the confidence filter's ID check
        driveable = _label(labels, "driveable")
        driveable = np.zeros(NUM_COLUMNS, np.float32) if driveable is None else np.asarray(driveable, np.float32)
        inter = _label(labels, "intersection")
        goal = _label(labels, "goal")
        goal = np.array([0.5, 0.4], np.float32) if goal is None else np.asarray(goal, np.float32)
        objects = tuple((getattr(frame, "extra", None) or {}).get("objects", ()))
        return OracleRaw(probs, driveable, 0.0 if inter is None else float(inter), goal, objects), 0.0


    def _facing(self, frame) -> int | None:
        truth = (getattr(frame, "extra", None) or {}).get("truth")
        if self.map is None or truth is None or getattr(truth, "intersection_id", None) is None or frame.pose is None:
            return None
        theta = float(frame.pose[2])
        for hid, d in self.map.directed.items():
            if d.start == truth.intersection_id:
                err = math.atan2(math.sin(theta - d.start_heading), math.cos(theta - d.start_heading))
                if abs(err) < math.radians(30.0):
                    return hid
        return None


def _label(labels, name: str):
    if isinstance(labels, dict):
        return labels.get(name)
    return getattr(labels, name, None)


class InferenceWorker:
    """Runs ``source.infer`` on one background thread; the loop polls with a timeout.

    One frame in flight at a time: a frame offered while the worker is busy is
    dropped (the newest frame is worth more than a queue of old ones). If the
    source hangs, ``poll`` keeps returning None and the stale rule stops the
    robot; the loop itself never blocks longer than its timeout.
    """

    def __init__(self, source) -> None:
        self.source = source
        self._inbox: queue.Queue = queue.Queue(maxsize=1)
        self._outbox: queue.Queue = queue.Queue()
        self.busy = False
        self.dropped = 0
        self.errors = 0
        self.last_error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hallnav-inference", daemon=True)
        self._thread.start()

    def offer(self, frame) -> bool:
        if self.busy:
            self.dropped += 1
            return False
        self.busy = True
        self._inbox.put(frame)
        return True

    def poll(self, timeout: float) -> tuple[object, object, float] | None:
        """(frame, raw, infer_ms) of a finished inference, or None within ``timeout``."""
        try:
            item = self._outbox.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None
        self.busy = False
        if isinstance(item, BaseException):
            self.errors += 1
            self.last_error = f"{type(item).__name__}: {item}"
            return None
        return item

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self._inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                raw, ms = self.source.infer(frame)
                self._outbox.put((frame, raw, ms))
            except Exception as exc:  # a bad frame must not kill the worker
                self._outbox.put(exc)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
