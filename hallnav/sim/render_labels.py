"""The labels of a rendered frame, by construction (paper A §3).

``Labeller`` is the part of ``Renderer`` that labels a frame from its pose and
its semantic buffer; it uses the renderer's ``world``, ``camera`` and
``front_m``. The four labels (``Labels``):

* ``hallway``: directed hallway ID from ``World.locate`` (None in an
  intersection square, off the walkways, or facing > 80 degrees off the hallway).
* ``driveable``: 64 floats, one per 10-px column slice: the number of rows,
  counted up from the bottom, that are driveable floor before the first pixel
  that is not, divided by the image height. A slice takes the *lowest* of its
  10 columns, so an obstacle covering any column of a slice cuts it.
* ``intersection``: 1 from the marker line onward (robot front), 0 at 40 cm
  before it and earlier, None in between (``World.locate``).
* ``goal``: the image point (u/width, v/height) of the far end of the hallway
  at floor level: the centreline point where the hallway reaches its end
  intersection, or, on a curved hallway whose end is hidden, the farthest
  centreline point still in line of sight. Obstacles do not move it (paper A
  §3.4). None when there is no hallway or the point is behind/outside the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.shared.contract import NUM_COLUMNS
from hallnav.sim.world import SEM_FLOOR, PoseInfo


@dataclass
class Labels:
    hallway: int | None
    driveable: np.ndarray | None  # (64,) float32 fractions of image height
    intersection: int | None
    goal: tuple[float, float] | None  # (u, v) normalised to [0, 1]


class Labeller:
    """Labels of a frame: the hallway, driveable and intersection labels and the goal point."""

    def _labels(self, pose, sem: np.ndarray) -> tuple[Labels, PoseInfo]:
        H, W = sem.shape
        info = self.world.locate(pose, front_m=self.front_m)
        drive = (sem == SEM_FLOOR)[::-1]
        n = np.where(drive.all(axis=0), H, np.argmin(drive, axis=0))
        slices = W // NUM_COLUMNS
        driveable = (n[: slices * NUM_COLUMNS].reshape(NUM_COLUMNS, slices).min(axis=1) / H).astype(np.float32)
        goal = self.goal_point(pose, info) if info.hallway is not None else None
        return Labels(info.hallway, driveable, info.intersection, goal), info

    def goal_point(self, pose, info: PoseInfo | None = None):
        """Normalised image point of the hallway's far end (module docstring), or None."""
        info = info or self.world.locate(pose, front_m=self.front_m)
        if info.hallway is None:
            return None
        x, y, th = pose
        cam = self.camera
        c, s = math.cos(th), math.sin(th)
        cam_xy = np.array([x + c * cam.forward_offset_m, y + s * cam.forward_offset_m])
        samples, ss_all = self._centreline(info.hallway)
        pts = samples[np.searchsorted(ss_all, max(info.s, 0.0)):]
        if len(pts) == 0:
            pts = samples[-1:]
        visible = self._line_of_sight(cam_xy, pts)
        blocked = np.flatnonzero(~visible)
        goal = pts[-1] if len(blocked) == 0 else pts[max(blocked[0] - 1, 0)]
        dx, dy = goal[0] - x, goal[1] - y
        px, py = c * dx + s * dy, -s * dx + c * dy
        u, v = cam.point_to_pixel(px, py, 0.0)
        if not (np.isfinite(u) and np.isfinite(v)):
            return None
        gu, gv = float(u) / cam.width, float(v) / cam.height
        if not (0.0 <= gu <= 1.0 and 0.0 <= gv <= 1.0):
            return None
        return (gu, gv)

    def _centreline(self, hallway_id: int):
        """Centreline points every 0.5 m (and the end point) of a directed hallway, cached."""
        cache = self.__dict__.setdefault("_centrelines", {})
        if hallway_id not in cache:
            d = self.world.map.directed[hallway_id]
            ss = np.append(np.arange(0.0, d.length, 0.5), d.length)
            cache[hallway_id] = (np.array([d.point_at(v) for v in ss]), ss)
        return cache[hallway_id]

    def _line_of_sight(self, origin: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """For each point, True when no wall segment crosses the line from ``origin``."""
        p0, p1 = self.world.walls.p0, self.world.walls.p1
        e = p1 - p0
        d = pts - origin  # (k, 2)
        wv = p0 - origin  # (n, 2)
        den = d[:, 0:1] * e[:, 1] - d[:, 1:2] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]) / den
            a = (wv[:, 0] * d[:, 1:2] - wv[:, 1] * d[:, 0:1]) / den
        cross = (t > 1e-6) & (t < 1.0 - 1e-6) & (a >= 0) & (a <= 1)
        return ~cross.any(axis=1)
