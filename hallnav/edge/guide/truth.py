"""The step distances a frame's dense labels say, and the ones a driveable boundary gives.

``steps.step_distances`` is the one definition of the guide's distances; this module feeds it
two kinds of floor points so that they can be compared:

* ``label_steps`` -- the ground truth, from a frame's dense labels (hallnav/shared/dataset_dense.py):
  in every image column, the first pixel counted up from the bottom that is not walkable is where
  the walkable floor ends; its depth (horizontal metres from the camera) along the pixel's own
  horizontal bearing puts it on the floor, robot frame. Where the depth has nothing (the sky) the
  column counts as free to ``max_range_m``. The named obstacles are the frame's object boxes with a
  ground point. Nothing here uses the ground homography for the distance, so the truth does not
  share the prediction's projection.
* ``boundary_steps`` -- from a 64-column driveable boundary (a label or a network's prediction)
  through ``Projector``'s virtual scan, exactly what the edge's guide stage does each frame.

Both take the guide's settings (``GuideConfig``: step length, corridor half width, side angle,
range) so that an evaluation measures what the robot would say. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hallnav.edge.guide.config import GuideConfig
from hallnav.edge.guide.steps import NamedObstacle, Steps, step_distances
from hallnav.shared.camera import CameraModel

SIDES = ("ahead", "left", "right")


def _kwargs(cfg: GuideConfig, camera: CameraModel) -> dict[str, float]:
    return dict(step_m=cfg.step_m, camera_x_m=camera.forward_offset_m, half_width_m=cfg.half_width_m,
                side_deg=cfg.side_deg, max_range_m=cfg.max_range_m)


def walkable_boundary(walkable: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                      max_range_m: float = 8.0) -> np.ndarray:
    """(W, 2) robot-frame floor points where each column's walkable floor ends (module docstring).

    ``walkable`` and ``depth_m`` are at the camera's size (``dataset_dense.to_frame_size``); depth is
    NaN or inf where there is none. A column walkable to the top takes its top pixel's depth.
    """
    walkable = np.asarray(walkable, bool)
    depth = np.asarray(depth_m, float)
    h, w = walkable.shape
    if depth.shape != (h, w) or (w, h) != (camera.width, camera.height):
        raise ValueError(f"walkable mask {walkable.shape} and depth {depth.shape} must both be the camera's "
                         f"{camera.height}x{camera.width}")
    up = walkable[::-1]                          # row 0 = the bottom row
    run = np.where(up.all(axis=0), h - 1, np.argmin(up, axis=0))
    rows = h - 1 - run                           # the first non-walkable row of each column
    cols = np.arange(w)
    d = depth[rows, cols]
    ray = camera.pixel_rays(cols.astype(float), rows.astype(float))
    bearing = np.arctan2(ray[:, 1], ray[:, 0])
    d = np.where(np.isfinite(d) & (d > 0), np.minimum(d, max_range_m), max_range_m)
    out = np.empty((w, 2))
    out[:, 0] = camera.forward_offset_m + d * np.cos(bearing)
    out[:, 1] = d * np.sin(bearing)
    return out


def named_obstacles(objects: Sequence[Mapping[str, Any]]) -> list[NamedObstacle]:
    """The object boxes that stand on the floor (a ``ground`` point), as ``NamedObstacle``s."""
    return [NamedObstacle(str(o["class"]), float(o["ground"][0]), float(o["ground"][1]))
            for o in objects if o.get("ground") is not None]


def label_steps(walkable: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                objects: Sequence[Mapping[str, Any]] = (), cfg: GuideConfig | None = None) -> Steps:
    """The ground-truth ``Steps`` of a frame from its walkable mask, depth and object boxes."""
    cfg = cfg or GuideConfig()
    boundary = walkable_boundary(walkable, depth_m, camera, cfg.max_range_m)
    return step_distances(boundary, np.empty((0, 2)), named_obstacles(objects), **_kwargs(cfg, camera))


def floor_steps(points: np.ndarray, camera: CameraModel, cfg: GuideConfig | None = None) -> Steps:
    """The ``Steps`` of robot-frame points where the floor ends (the segmentation's), as the edge has them."""
    return step_distances(points, np.empty((0, 2)), (), **_kwargs(cfg or GuideConfig(), camera))


def boundary_steps(driveable: Sequence[float], camera: CameraModel, cfg: GuideConfig | None = None,
                   projector: Any = None) -> Steps:
    """The ``Steps`` of a 64-column driveable boundary (fractions of the image height), as the edge has them.

    ``projector``: a ``perception.Projector`` of ``camera`` to reuse over many frames."""
    cfg = cfg or GuideConfig()
    if projector is None:
        from hallnav.edge.perception import Projector

        projector = Projector(camera, cfg.max_range_m)
    scan = projector.scan(np.asarray(driveable, float))
    return step_distances(scan.xy, np.empty((0, 2)), (), **_kwargs(cfg, camera))
