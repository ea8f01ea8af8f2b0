"""Camera sources behind one small interface: connect / read / disconnect.

Every source is a context manager and yields 640x360 RGB ``CameraFrame``\\ s::

    with make_camera(cfg.camera) as cam:
        frame = cam.read(timeout=0.1)   # None on a stall: the safety rule sees it
        if frame is not None:
            frame.rgb, frame.t_capture_ns

Hardware sources run a reader thread that keeps only the newest frame, so a
slow loop never works on a stale queue and a stalled or unplugged camera is a
``None`` from ``read``, never a hang. Implementations, chosen by the config's
``type:``: ``v4l2`` (raw 1920x1080 UYVY, converted like paper A's robot),
``gstreamer`` (an appsink pipeline), ``file`` (a video), ``folder`` (images),
``sim`` (the simulator's camera), and ``synthetic`` (frames from a callable,
for tests and the benchmark; can be stalled on purpose).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hallnav.edge import config as C
from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH

if TYPE_CHECKING:
    import cv2  # for annotations only; the code imports cv2 where it uses it

log = logging.getLogger(__name__)

WIDTH, HEIGHT = INPUT_WIDTH, INPUT_HEIGHT
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


class CameraError(RuntimeError):
    """A camera that cannot be opened; the message names it and what was expected."""


@dataclass
class CameraFrame:
    rgb: np.ndarray  # (360, 640, 3) uint8
    t_capture_ns: int  # wall clock (time.time_ns) when the frame was grabbed
    seq: int
    labels: Any = None  # sim only: ground-truth labels
    pose: Any = None  # sim only: true pose
    convert_ms: float = 0.0  # time spent converting to 640x360 RGB
    extra: dict = field(default_factory=dict)


# --- conversions ------------------------------------------------------------------


def uyvy_to_rgb(buf: np.ndarray | bytes, width: int = 1920, height: int = 1080,
                method: str = "decimate") -> np.ndarray:
    """Raw UYVY 4:2:2 (width x height) to 640x360 RGB.

    ``area``: full-resolution ``cv2.cvtColor(COLOR_YUV2RGB_UYVY)`` then
    ``cv2.resize(INTER_AREA)`` -- paper A's path. ``decimate``: pick every 3rd
    row and every 3rd pixel out of the packed buffer first (for a 3:1 scale:
    pixel 3j is Y0 of pair 3m or Y1 of pair 3m+1), each output pair keeping the
    chroma of its first source pair, then convert 640x360 only -- ~10x faster,
    with nearest-neighbour aliasing.
    """
    import cv2

    raw = np.frombuffer(buf, dtype=np.uint8) if isinstance(buf, (bytes, bytearray, memoryview)) else np.asarray(buf)
    if raw.size != width * height * 2:
        raise ValueError(f"UYVY buffer has {raw.size} bytes, expected {width * height * 2} for {width}x{height}")
    if method == "area" or width != 3 * WIDTH or height != 3 * HEIGHT:
        rgb = cv2.cvtColor(raw.reshape(height, width, 2), cv2.COLOR_YUV2RGB_UYVY)
        if (width, height) != (WIDTH, HEIGHT):
            rgb = cv2.resize(rgb, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
        return rgb
    # One UYVY pair is one 32-bit word: copy pair 3m whole (U Y0 V, and a Y1 overwritten next), then
    # byte 3 (Y1) from pair 3m+1 -- two strided copies instead of four single-byte ones.
    raw = np.ascontiguousarray(raw, dtype=np.uint8)  # a no-op for a driver's buffer
    words = raw.view(np.uint32).reshape(height, width // 2)[1::3]  # middle row of each 3-row block
    packed = words[:, 0::3].copy().view(np.uint8).reshape(HEIGHT, WIDTH // 2, 4)
    packed[..., 3] = raw.reshape(height, width // 2, 4)[1::3, 1::3, 3]
    return cv2.cvtColor(packed.reshape(HEIGHT, WIDTH, 2), cv2.COLOR_YUV2RGB_UYVY)


def to_rgb640(bgr_or_rgb: np.ndarray, is_bgr: bool) -> np.ndarray:
    """Any decoded OpenCV image to 640x360 RGB."""
    import cv2

    img = bgr_or_rgb
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if is_bgr else cv2.COLOR_RGBA2RGB)
    elif is_bgr:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.shape[:2] != (HEIGHT, WIDTH):
        img = cv2.resize(img, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


# --- the interface -------------------------------------------------------------------


class CameraSource:
    """connect / read / disconnect, and a context manager around them."""

    name = "camera"

    def connect(self) -> None:
        raise NotImplementedError

    def read(self, timeout: float) -> CameraFrame | None:
        """The next frame newer than the last one returned, or None after ``timeout`` seconds."""
        raise NotImplementedError

    def disconnect(self) -> None:
        raise NotImplementedError

    @property
    def stats(self) -> dict:
        return {}

    def __enter__(self) -> CameraSource:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()


class ThreadedCamera(CameraSource):
    """A reader thread calls ``_grab()`` and keeps only the newest frame.

    ``_grab`` returns an RGB frame, or None when the device gave nothing (it
    may block; the thread absorbs that). ``read`` never waits longer than its
    timeout. End of a finite source (a file without loop) is ``finished``.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: CameraFrame | None = None
        self._returned_seq = -1
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.overwritten = 0  # frames replaced before anyone read them
        self.timeouts = 0
        self.errors = 0
        self.finished = False

    def _open(self) -> None:
        raise NotImplementedError

    def _grab(self) -> tuple[np.ndarray, float] | None:
        raise NotImplementedError

    def _close(self) -> None:
        pass

    def connect(self) -> None:
        self._open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name=f"hallnav-camera-{self.name}", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                got = self._grab()
            except Exception as exc:  # a driver hiccup is a missing frame, not a dead thread
                self.errors += 1
                log.warning("camera %s: grab failed: %s", self.name, exc)
                got = None
                time.sleep(0.05)
            if got is None:
                if self.finished:
                    return
                continue
            rgb, convert_ms = got
            with self._cond:
                if self._latest is not None and self._latest.seq > self._returned_seq:
                    self.overwritten += 1
                self._latest = CameraFrame(rgb, time.time_ns(), self._seq, convert_ms=convert_ms)
                self._seq += 1
                self.frames += 1
                self._cond.notify_all()

    def read(self, timeout: float) -> CameraFrame | None:
        deadline = time.monotonic() + max(0.0, timeout)
        with self._cond:
            while self._latest is None or self._latest.seq <= self._returned_seq:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    self.timeouts += 1
                    return None
                self._cond.wait(left)
            frame = self._latest
            self._returned_seq = frame.seq
            return frame

    def disconnect(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.warning("camera %s: reader thread still blocked in the driver; leaving it", self.name)
        self._close()

    @property
    def stats(self) -> dict:
        return {"frames": self.frames, "overwritten": self.overwritten, "timeouts": self.timeouts,
                "errors": self.errors}


class _Pacer:
    """Sleeps so that a file or folder plays at ``fps`` (0: as fast as possible)."""

    def __init__(self, fps: float) -> None:
        self.period = 1.0 / fps if fps > 0 else 0.0
        self.next = time.monotonic()

    def wait(self, stop: threading.Event) -> None:
        if self.period:
            self.next += self.period
            delay = self.next - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            else:
                self.next = time.monotonic()


# --- implementations -----------------------------------------------------------------------


class _CaptureCamera(ThreadedCamera):
    """A camera read through one ``cv2.VideoCapture`` (``self.cap``, opened by ``_open``)."""

    cap: cv2.VideoCapture | None = None

    def _close(self) -> None:
        if self.cap is not None:
            self.cap.release()

    @staticmethod
    def _convert_bgr(bgr: np.ndarray) -> tuple[np.ndarray, float]:
        """640x360 RGB from a BGR frame, and the milliseconds the conversion took."""
        t0 = time.perf_counter()
        rgb = to_rgb640(bgr, is_bgr=True)
        return rgb, (time.perf_counter() - t0) * 1000.0


class V4L2Camera(_CaptureCamera):
    """A V4L2 device delivering raw UYVY at 1920x1080 (a Jetson camera), converted to 640x360 RGB."""

    name = "v4l2"

    def __init__(self, cfg: C.V4L2CameraConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.cap = None

    def _open(self) -> None:
        import cv2

        cap = cv2.VideoCapture(self.cfg.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise CameraError(f"camera {self.cfg.device}: cannot open V4L2 device (is it plugged in, and "
                              "readable by this user?)")
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*"UYVY"))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.cfg.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.cfg.height)
        cap.set(cv2.CAP_PROP_FPS, self.cfg.fps)
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)  # we convert: raw UYVY out of the driver
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self.cap = cap

    def _grab(self):
        ok, raw = self.cap.read()
        if not ok or raw is None:
            time.sleep(0.01)
            return None
        t0 = time.perf_counter()
        rgb = uyvy_to_rgb(raw.reshape(-1), self.cfg.width, self.cfg.height, self.cfg.convert)
        return rgb, (time.perf_counter() - t0) * 1000.0



class GStreamerCamera(_CaptureCamera):
    """``cv2.VideoCapture(pipeline, cv2.CAP_GSTREAMER)``; the pipeline should end in a BGR appsink."""

    name = "gstreamer"

    def __init__(self, cfg: C.GStreamerCameraConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.cap = None

    def _open(self) -> None:
        import cv2

        if not any("GStreamer" in line and "YES" in line for line in cv2.getBuildInformation().splitlines()):
            raise CameraError("camera gstreamer: this OpenCV is built without GStreamer "
                              "(on a Jetson use the system python3-opencv, or camera type v4l2)")
        cap = cv2.VideoCapture(self.cfg.pipeline, cv2.CAP_GSTREAMER)
        if not cap.isOpened():
            raise CameraError(f"camera gstreamer: pipeline did not start: {self.cfg.pipeline!r}")
        self.cap = cap

    def _grab(self):
        ok, bgr = self.cap.read()
        if not ok or bgr is None:
            time.sleep(0.01)
            return None
        return self._convert_bgr(bgr)



class VideoFileCamera(_CaptureCamera):
    """A video file played at ``fps``; at its end it loops or finishes."""

    name = "file"

    def __init__(self, cfg: C.FileCameraConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.cap = None
        self.pacer = _Pacer(cfg.fps)

    def _open(self) -> None:
        import cv2

        if not Path(self.cfg.path).is_file():
            raise CameraError(f"camera file {self.cfg.path}: no such video file")
        cap = cv2.VideoCapture(self.cfg.path)
        if not cap.isOpened():
            raise CameraError(f"camera file {self.cfg.path}: not a video OpenCV can decode")
        self.cap = cap

    def _grab(self):
        import cv2

        self.pacer.wait(self._stop)
        ok, bgr = self.cap.read()
        if not ok:
            if self.cfg.loop:
                self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, bgr = self.cap.read()
            if not ok:
                self.finished = True
                return None
        return self._convert_bgr(bgr)



class FolderCamera(ThreadedCamera):
    """The images of a folder in name order, played at ``fps``."""

    name = "folder"

    def __init__(self, cfg: C.FolderCameraConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.files: list[Path] = []
        self.index = 0
        self.pacer = _Pacer(cfg.fps)

    def _open(self) -> None:
        folder = Path(self.cfg.path)
        if not folder.is_dir():
            raise CameraError(f"camera folder {folder}: no such folder")
        self.files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"camera folder {folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in it")

    def _grab(self):
        import cv2

        self.pacer.wait(self._stop)
        if self.index >= len(self.files):
            if not self.cfg.loop:
                self.finished = True
                return None
            self.index = 0
        path = self.files[self.index]
        self.index += 1
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            self.errors += 1
            log.warning("camera folder: cannot decode %s; skipped", path)
            return None
        t0 = time.perf_counter()
        rgb = to_rgb640(bgr, is_bgr=True)
        return rgb, (time.perf_counter() - t0) * 1000.0


class SyntheticCamera(ThreadedCamera):
    """Frames from ``make(seq) -> RGB`` at ``fps``; ``stall()`` / ``unstall()`` simulate a dead camera.

    With ``uyvy=True`` each frame travels the 1080p UYVY path (packed by
    hallnav.shared.camera.rgb_to_uyvy_1080p once, converted every frame), so
    the benchmark times the real conversion.
    """

    name = "synthetic"

    def __init__(self, make: Callable[[int], np.ndarray] | None = None, fps: float = 30.0,
                 uyvy: bool = False, convert: str = "decimate") -> None:
        super().__init__()
        self.make = make or _test_pattern
        self.pacer = _Pacer(fps)
        self.uyvy = uyvy
        self.convert = convert
        self._uyvy_cache: tuple[int, bytes] | None = None
        self.stalled = threading.Event()
        self.n = 0

    def _open(self) -> None:
        pass

    def stall(self) -> None:
        self.stalled.set()

    def unstall(self) -> None:
        self.stalled.clear()

    def _grab(self):
        self.pacer.wait(self._stop)
        if self.stalled.is_set():
            return None
        rgb = self.make(self.n)
        self.n += 1
        if not self.uyvy:
            return rgb, 0.0
        from hallnav.shared.camera import rgb_to_uyvy_1080p

        key = id(rgb)
        if self._uyvy_cache is None or self._uyvy_cache[0] != key:
            self._uyvy_cache = (key, rgb_to_uyvy_1080p(rgb))
        t0 = time.perf_counter()
        out = uyvy_to_rgb(self._uyvy_cache[1], method=self.convert)
        return out, (time.perf_counter() - t0) * 1000.0


_PATTERN: np.ndarray | None = None


def _test_pattern(seq: int) -> np.ndarray:
    global _PATTERN
    if _PATTERN is None:
        yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
        _PATTERN = np.stack([(xx * 255 // WIDTH), (yy * 255 // HEIGHT), ((xx + yy) % 256)], axis=-1).astype(np.uint8)
    return _PATTERN


class SimCamera(CameraSource):
    """The simulator's camera: ``read`` renders the world as it is now (no thread).

    In lockstep the loop alternates render and step, so there is nothing to
    wait for; in real time the world advances between reads. ``uyvy=True``
    sends every frame through the 1080p UYVY conversion, as on the robot.
    """

    name = "sim"

    def __init__(self, sim, uyvy: bool = False, convert: str = "decimate") -> None:
        self.sim = sim
        self.uyvy = uyvy
        self.convert = convert
        self.seq = 0
        self.stalled = False
        self.frames = 0

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def read(self, timeout: float) -> CameraFrame | None:
        if self.stalled:
            time.sleep(max(0.0, timeout))
            return None
        frame = self.sim.camera_frame()
        t_ns = time.time_ns()
        rgb = frame.rgb
        convert_ms = 0.0
        if self.uyvy:
            from hallnav.shared.camera import rgb_to_uyvy_1080p

            packed = rgb_to_uyvy_1080p(rgb)
            t0 = time.perf_counter()
            rgb = uyvy_to_rgb(packed, method=self.convert)
            convert_ms = (time.perf_counter() - t0) * 1000.0
        self.seq += 1
        self.frames += 1
        return CameraFrame(rgb, t_ns, self.seq, labels=frame.labels, pose=frame.pose, convert_ms=convert_ms,
                           extra={"truth": frame.truth, "objects": self._objects(frame.pose)})

    def _objects(self, pose) -> tuple:
        """The people and furniture whose near side stands on the floor in view: ``NamedObstacle``s (what
        a detector names; ground truth, so sim_oracle perception can hand them on). Hidden ones too:
        the guide checks each against the driveable boundary."""
        from hallnav.edge.guide.steps import NamedObstacle

        obstacles = self.sim.crowd.obstacles()
        if pose is None or not obstacles:
            return ()
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        xy = np.array([o.xy for o in obstacles], float) - (x, y)
        local = np.stack([xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c], axis=1)
        d = np.maximum(np.hypot(local[:, 0], local[:, 1]), 1e-6)
        radius = np.array([o.radius for o in obstacles], float)
        contact = local * np.clip(1.0 - radius / d, 0.0, 1.0)[:, None]   # its side facing the camera
        cam = self.sim.renderer.camera
        u, v = cam.ground_to_pixel(contact[:, 0], contact[:, 1])
        with np.errstate(invalid="ignore"):
            seen = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        return tuple(NamedObstacle(obstacles[i].kind, float(contact[i, 0]), float(contact[i, 1]))
                     for i in np.flatnonzero(seen))

    @property
    def stats(self) -> dict:
        return {"frames": self.frames}


def make_camera(cfg: C.CameraConfig, sim=None) -> CameraSource:
    """The camera source the config's ``type`` names (``sim`` needs the simulation)."""
    if isinstance(cfg, C.V4L2CameraConfig):
        return V4L2Camera(cfg)
    if isinstance(cfg, C.GStreamerCameraConfig):
        return GStreamerCamera(cfg)
    if isinstance(cfg, C.FileCameraConfig):
        return VideoFileCamera(cfg)
    if isinstance(cfg, C.FolderCameraConfig):
        return FolderCamera(cfg)
    if isinstance(cfg, C.SimCameraConfig):
        if sim is None:
            raise CameraError("camera sim: needs the simulator (drive type sim, or the sim section)")
        return SimCamera(sim, uyvy=cfg.uyvy)
    if isinstance(cfg, C.SyntheticCameraConfig):
        return SyntheticCamera(fps=cfg.fps, uyvy=cfg.uyvy, convert=cfg.convert)
    raise CameraError(f"camera: no implementation for {type(cfg).__name__}")
