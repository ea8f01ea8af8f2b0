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

With ``Renderer.render(..., with_dense=True)`` a frame also gets paper B's
dense labels (``DenseLabels``, stored as dataset_dense.py describes): the
per-pixel class (contract.SEG_CLASSES) of the same semantic buffer, each
actor's pixels taking its own kind (person, table, chair, pillar); the
horizontal depth of every pixel; and a box per visible actor with its class,
the point where its cylinder meets the floor nearest the camera, and that
point's distance. The class map's floor pixels are exactly the driveable
label's, so the two never disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.shared.contract import NUM_COLUMNS, OBJECT_CLASSES, SEG_CLASSES
from hallnav.sim.world import SEM_FLOOR, SEM_GRASS, SEM_OBJECT, SEM_PERSON, SEM_SKY, SEM_WALL, PoseInfo

_CLASS = {name: i for i, name in enumerate(SEG_CLASSES)}
# The renderer's semantic buffer -> class IDs; actors' pixels are then given their own kind.
_SEM_TO_CLASS = np.zeros(256, np.uint8)
for _sem, _name in ((SEM_SKY, "sky"), (SEM_FLOOR, "floor"), (SEM_GRASS, "grass"), (SEM_WALL, "wall"),
                    (SEM_PERSON, "person"), (SEM_OBJECT, "obstacle")):
    _SEM_TO_CLASS[_sem] = _CLASS[_name]


@dataclass
class Labels:
    hallway: int | None
    driveable: np.ndarray | None  # (64,) float32 fractions of image height
    intersection: int | None
    goal: tuple[float, float] | None  # (u, v) normalised to [0, 1]


@dataclass
class DenseLabels:
    """Paper B's labels of a frame (module docstring; the stored form is dataset_dense.py's)."""

    classes: np.ndarray  # (H, W) uint8 IDs of contract.SEG_CLASSES
    depth: np.ndarray  # (H, W) float32 horizontal metres from the camera; inf = none (sky)
    objects: list[dict]  # class, box [x0, y0, x1, y1] (pixel edges), contact, ground, distance_m, pixels


def object_class(ob) -> str:
    """The box class of an actor: its kind when that is one of contract.OBJECT_CLASSES, else "obstacle"."""
    kind = str(getattr(ob, "kind", "person"))
    return kind if kind in OBJECT_CLASSES else "obstacle"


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

    def _dense_labels(self, pose, sem: np.ndarray, ids: np.ndarray, depth: np.ndarray, obstacles) -> DenseLabels:
        """Class map, depth and boxes from the semantic buffer, the instance map (1 + index in ``obstacles``)
        and the depth of one rendered frame."""
        classes = _SEM_TO_CLASS[sem]
        drawn = np.flatnonzero(np.bincount(ids.ravel(), minlength=len(obstacles) + 1)[1:])
        if len(drawn):
            lut = np.zeros(len(obstacles) + 1, np.uint8)
            lut[drawn + 1] = [_CLASS[object_class(obstacles[k])] for k in drawn]
            np.copyto(classes, lut[ids], where=ids > 0)
        objects = [self._object_box(pose, obstacles[k], ids == k + 1) for k in drawn]
        return DenseLabels(classes, depth, objects)

    def _object_box(self, pose, ob, pixels: np.ndarray) -> dict:
        """One actor's box (its drawn pixels) and the floor point of its cylinder nearest the camera."""
        import cv2

        x0, y0, w, h = cv2.boundingRect(pixels.view(np.uint8))
        x, y, th = pose
        cam = self.camera
        c, s = math.cos(th), math.sin(th)
        dx, dy = float(ob.xy[0]) - x, float(ob.xy[1]) - y
        px, py = c * dx + s * dy, -s * dx + c * dy  # the actor's centre, robot frame
        qx, qy = px - cam.forward_offset_m, py  # ... from the camera
        dist = math.hypot(qx, qy)
        r = min(float(ob.radius), dist)
        gx, gy = px - r * qx / max(dist, 1e-9), py - r * qy / max(dist, 1e-9)
        u, v = cam.ground_to_pixel(gx, gy)
        contact = [float(u) + 0.5, float(v) + 0.5] if np.isfinite(u) and np.isfinite(v) else None
        return {"class": object_class(ob), "box": [x0, y0, x0 + w, y0 + h], "contact": contact,
                "ground": [gx, gy], "distance_m": dist - r, "pixels": int(np.count_nonzero(pixels))}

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
