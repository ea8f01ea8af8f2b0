"""The obstacle memory behind the local costmap: obstacle points that left the camera's view, kept in the
odometry frame for the rolling costmap (hallnav.edge.costmap). Pure: no I/O, no clock."""

from __future__ import annotations

import math

import numpy as np


class ObstacleMemory:
    """A short memory of obstacles that left the camera's view (paper A's small local costmap).

    The camera sees a wedge of floor that starts ~0.5 m ahead; a chair the
    robot is passing leaves that wedge long before the robot is past it, and a
    turn toward it would hit it. Each frame the scan's obstacle points are
    stored in the odometry frame; a stored point that no longer projects into
    the image (beside or under the camera) is kept for ``memory_s`` while
    within ``radius_m``; a point that still projects into the image is
    replaced by the new scan once it is older than ``persist_s``, which
    bridges a detection the network drops for a few frames and still forgets
    a pedestrian who walked off. Nearer than ``near_unseen_m``, in the
    image's bottom rows, the network misses the near part of a chair for
    longer than that, so a point there is kept for ``near_unseen_s``. With
    ``cell_m`` one point per cell is kept (the newest), so a memory as wide as
    the costmap stays a few hundred points.
    """

    def __init__(self, camera, memory_s: float = 30.0, radius_m: float = 2.5, max_points: int = 4000,
                 persist_s: float = 0.0, near_unseen_m: float = 0.0, near_unseen_s: float = 10.0,
                 cell_m: float = 0.0) -> None:
        self.camera = camera
        self.cell_m = cell_m
        self.persist_s = persist_s
        self.near_unseen_m = near_unseen_m
        self.near_unseen_s = near_unseen_s
        self.memory_s = memory_s
        self.radius_m = radius_m
        self.max_points = max_points
        self.points = np.zeros((0, 2))  # odometry frame
        self.stamps = np.zeros(0)
        self._to_image = camera.ground_to_image_matrix().T  # built once, not on every frame

    def in_image(self, local: np.ndarray) -> np.ndarray:
        """Which robot-frame floor points project inside the image."""
        homogeneous = np.empty((len(local), 3))  # then as CameraModel.ground_to_pixel
        homogeneous[:, :2] = local
        homogeneous[:, 2] = 1.0
        p = homogeneous @ self._to_image
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(p[..., 2] > 1e-9, p[..., 2], np.nan)
            u, v = p[..., 0] / w, p[..., 1] / w
            # NaN and +-inf fail these comparisons: no isfinite needed.
            return (u >= 0) & (u < self.camera.width) & (v >= 0) & (v < self.camera.height)

    def update(self, now: float, pose: tuple[float, float, float], hits: np.ndarray) -> np.ndarray:
        """Remember ``hits`` (robot frame); return them plus the remembered out-of-view points (robot frame)."""
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        hits = np.asarray(hits, dtype=float).reshape(-1, 2)
        kept = np.zeros((0, 2))
        if self.points.size:
            d = self.points - np.array([x, y])
            local = np.empty_like(d)
            local[:, 0] = d[:, 0] * c + d[:, 1] * s
            local[:, 1] = -d[:, 0] * s + d[:, 1] * c
            rng = np.hypot(local[:, 0], local[:, 1])
            age = now - self.stamps
            # In view: replaced by the new scan once older than persist_s (the network loses a close
            # person or chair for a second at a time; it is still there). Out of view: kept while near.
            # In the bottom rows (nearer than near_unseen_m): kept for near_unseen_s, so a ghost of someone
            # who came that close and left cannot hold the robot for long.
            seen = self.in_image(local)
            near = rng < self.near_unseen_m
            keep = (rng < self.radius_m) & (age <= self.memory_s) & (
                ~seen | (age <= self.persist_s) | (near & (age <= self.near_unseen_s)))
            self.points, self.stamps = self.points[keep], self.stamps[keep]
            kept = local[keep]
        if hits.size:
            world = np.empty_like(hits)
            world[:, 0] = x + hits[:, 0] * c - hits[:, 1] * s
            world[:, 1] = y + hits[:, 0] * s + hits[:, 1] * c
            points = np.concatenate([self.points, world])
            stamps = np.concatenate([self.stamps, np.full(len(world), now)])
            if self.cell_m > 0.0:  # one point per cell, the newest: a wall seen for 10 frames is not 10 walls
                cell = np.floor(points[::-1] / self.cell_m).astype(np.int64)
                _, first = np.unique(cell[:, 0] * 1_000_003 + cell[:, 1], return_index=True)
                keep_idx = np.sort(len(points) - 1 - first)
                points, stamps = points[keep_idx], stamps[keep_idx]
            self.points, self.stamps = points[-self.max_points:], stamps[-self.max_points:]
        return np.concatenate([hits, kept]) if kept.size else hits

    def clear(self) -> None:
        self.points, self.stamps = np.zeros((0, 2)), np.zeros(0)


# --- route executor --------------------------------------------------------------------

# The approach ends this near the intersection centre: braking to a standstill on the exact spot
# would take the last centimetres at a crawl, and a planner that sees the far wall there may stop short.
