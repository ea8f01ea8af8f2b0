"""The robot's camera: a wide pinhole model and its image-to-ground homography.

Paper A uses one forward camera with a 2.5 mm M12 lens, 130 degrees horizontal
field of view, on a small robot. We model it as an ideal pinhole (the simulator
renders it exactly; a real lens is undistorted to this model first) at 640x360:

* focal length ``f = (width/2) / tan(hfov/2)`` = 149.2 px (square pixels),
  principal point at the image centre ``((w-1)/2, (h-1)/2)`` = (319.5, 179.5);
  pixel ``(u, v)`` with integer values is the *centre* of column u, row v;
  vertical field of view 2*atan(180/149.2) = 100.7 degrees;
* mounted ``mount_height_m`` above the floor, ``forward_offset_m`` ahead of the
  robot centre (the rotation axis), pitched down by ``pitch_deg``, no roll.

Frames: the ROBOT frame is x forward, y left, z up, origin on the floor under
the robot centre. The ground homography ``H`` maps an image pixel ``(u, v, 1)``
to the floor point ``(x, y, 1)`` in that frame (metres); the edge uses it to
project the driveable boundary into a virtual laser scan (paper A §3.2).
Pixels on or above the horizon do not meet the floor: ``pixel_to_ground``
returns NaN for them.

This module is pure numpy so that the edge can import it without OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera on the robot; see the module docstring for conventions."""

    width: int = 640
    height: int = 360
    hfov_deg: float = 130.0
    mount_height_m: float = 0.50
    pitch_deg: float = 12.0  # down-tilt: positive looks at the floor
    forward_offset_m: float = 0.20

    def __post_init__(self) -> None:
        if not (isinstance(self.width, int) and isinstance(self.height, int)) or self.width < 8 or self.height < 8:
            raise ValueError(f"camera width/height must be integers >= 8, got {self.width!r}x{self.height!r}")
        if not 10.0 <= float(self.hfov_deg) <= 170.0:
            raise ValueError(f"camera hfov_deg must be in 10..170 (a pinhole model), got {self.hfov_deg!r}")
        if not 0.05 <= float(self.mount_height_m) <= 5.0:
            raise ValueError(f"camera mount_height_m must be in 0.05..5 m, got {self.mount_height_m!r}")
        if not -45.0 <= float(self.pitch_deg) <= 80.0:
            raise ValueError(f"camera pitch_deg (down-tilt) must be in -45..80, got {self.pitch_deg!r}")
        if not -2.0 <= float(self.forward_offset_m) <= 2.0:
            raise ValueError(f"camera forward_offset_m must be in -2..2 m, got {self.forward_offset_m!r}")

    # -- intrinsics / extrinsics -------------------------------------------------

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal_px))

    def intrinsics(self) -> np.ndarray:
        """3x3 K for OpenCV-style camera coordinates (x right, y down, z forward)."""
        f = self.focal_px
        return np.array([[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]])

    def rotation_cam_to_robot(self) -> np.ndarray:
        """R with ``d_robot = R @ d_cam``: columns are the camera's right, down, forward axes."""
        p = math.radians(self.pitch_deg)
        right = [0.0, -1.0, 0.0]
        down = [-math.sin(p), 0.0, -math.cos(p)]
        forward = [math.cos(p), 0.0, -math.sin(p)]
        return np.array([right, down, forward]).T

    @property
    def position(self) -> np.ndarray:
        """Optical centre in the robot frame (metres)."""
        return np.array([self.forward_offset_m, 0.0, self.mount_height_m])

    def pixel_rays(self, u: Any, v: Any) -> np.ndarray:
        """Ray directions (..., 3) in the robot frame, not normalised, for pixels (u, v)."""
        u = np.asarray(u, dtype=float)
        v = np.asarray(v, dtype=float)
        K = self.intrinsics()
        dc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
        return dc @ self.rotation_cam_to_robot().T

    @property
    def horizon_row(self) -> float:
        """Image row of the horizon (rays at this row are level)."""
        return (self.height - 1) / 2.0 - self.focal_px * math.tan(math.radians(self.pitch_deg))

    # -- ground plane -----------------------------------------------------------

    def ground_to_image_matrix(self) -> np.ndarray:
        """3x3 G: ground (x, y, 1) in the robot frame -> homogeneous pixel. Inverse of H."""
        R = self.rotation_cam_to_robot()
        c = self.position
        # pixel ~ K R^T (P - c) with P = (x, y, 0): columns e1, e2 and -c.
        M = np.array([[1.0, 0.0, -c[0]], [0.0, 1.0, -c[1]], [0.0, 0.0, -c[2]]])
        return self.intrinsics() @ R.T @ M

    def ground_homography(self) -> np.ndarray:
        """3x3 H: image pixel (u, v, 1) -> ground (x fwd, y left, 1), robot frame, metres."""
        H = np.linalg.inv(self.ground_to_image_matrix())
        return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H

    def pixel_to_ground(self, u: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
        """Floor point (x, y) in the robot frame for pixels (u, v); NaN on/above the horizon."""
        d = self.pixel_rays(u, v)
        dz = d[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < -1e-9, self.mount_height_m / -dz, np.nan)
        x = self.forward_offset_m + t * d[..., 0]
        y = t * d[..., 1]
        return x, y

    def ground_to_pixel(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (u, v) of floor points (x, y) in the robot frame; NaN behind the camera."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        G = self.ground_to_image_matrix()
        p = np.stack([x, y, np.ones_like(x)], axis=-1) @ G.T
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(p[..., 2] > 1e-9, p[..., 2], np.nan)
            return p[..., 0] / w, p[..., 1] / w

    def point_to_pixel(self, x: Any, y: Any, z: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (u, v) of 3-D points in the robot frame; NaN behind the camera."""
        P = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)), axis=-1)
        pc = (P - self.position) @ self.rotation_cam_to_robot()  # = R^T (P - c)
        K = self.intrinsics()
        with np.errstate(divide="ignore", invalid="ignore"):
            zc = np.where(pc[..., 2] > 1e-9, pc[..., 2], np.nan)
            return K[0, 0] * pc[..., 0] / zc + K[0, 2], K[1, 1] * pc[..., 1] / zc + K[1, 2]

    # -- serialisation ----------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for dataset manifests, checkpoints and edge config."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraModel:
        """Inverse of ``to_dict``; unknown keys are an error naming the key."""
        if not isinstance(d, dict):
            raise ValueError(f"camera model must be a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown camera key {unknown[0]!r} (expected: {', '.join(sorted(known))})")
        kwargs = dict(d)
        for key in ("width", "height"):
            if key in kwargs and isinstance(kwargs[key], float) and kwargs[key].is_integer():
                kwargs[key] = int(kwargs[key])
        return cls(**kwargs)


def rgb_to_uyvy_1080p(rgb: np.ndarray, width: int = 1920, height: int = 1080) -> bytes:
    """Upscale an RGB frame and pack it as UYVY 4:2:2 (BT.601 limited range), as a Jetson camera delivers.

    The inverse is ``cv2.cvtColor(buf.reshape(h, w, 2), cv2.COLOR_YUV2RGB_UYVY)``,
    which is the edge's conversion path. Colour is converted at the source
    resolution and the planes are resized, which is much cheaper than converting
    2 Mpixel.
    """
    import cv2  # lazy: the edge imports this module without needing cv2 for the camera model

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be an (h, w, 3) uint8 image, got shape {rgb.shape} dtype {rgb.dtype}")
    if width % 2 or width < 2 or height < 1:
        raise ValueError(f"UYVY needs an even width >= 2, got {width}x{height}")
    f = rgb.astype(np.float32)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    y = 16.0 + 0.256788 * r + 0.504129 * g + 0.097906 * b
    cb = 128.0 - 0.148223 * r - 0.290993 * g + 0.439216 * b
    cr = 128.0 + 0.439216 * r - 0.367788 * g - 0.071427 * b
    Y = cv2.resize(np.clip(y + 0.5, 0, 255).astype(np.uint8), (width, height), interpolation=cv2.INTER_LINEAR)
    U = cv2.resize(np.clip(cb + 0.5, 0, 255).astype(np.uint8), (width // 2, height), interpolation=cv2.INTER_LINEAR)
    V = cv2.resize(np.clip(cr + 0.5, 0, 255).astype(np.uint8), (width // 2, height), interpolation=cv2.INTER_LINEAR)
    out = np.empty((height, width // 2, 4), dtype=np.uint8)
    out[..., 0] = U
    out[..., 1] = Y[:, 0::2]
    out[..., 2] = V
    out[..., 3] = Y[:, 1::2]
    return out.tobytes()
