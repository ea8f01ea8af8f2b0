"""Walkable distances and the nearest named obstacle, in steps (paper B's 40 cm), from one frame.

Paper B measures with a depth camera; here everything on the floor comes from the
monocular camera's ground homography, as the driveable boundary's virtual scan
already does. A direction's distance is how far a person could walk that way in a
corridor ``half_width_m`` either side of the line before the walkable floor ends (a
wall, an obstacle, the edge of the floor, or the end of what the camera sees):

    ahead   straight on
    left    ``side_deg`` to the left of the robot's heading
    right   ``side_deg`` to the right

measured from the camera, as paper B's distances are. Obstacles are named objects
(a detector's, or the simulator's truth): each has a name and the robot-frame point
where it stands on the floor. One counts only where the boundary agrees that
something ends the floor there (within ``seen_tol_m``), so an object hidden behind a
wall or behind a nearer object is not announced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.edge.safety import free_distance


@dataclass(frozen=True)
class NamedObstacle:
    """An obstacle with a class name: where it stands on the floor, robot frame (x forward, y left), m."""

    name: str
    x: float
    y: float


@dataclass(frozen=True)
class Steps:
    """One frame's guidance distances, in whole steps and in metres."""

    step_m: float
    ahead: int
    left: int
    right: int
    ahead_m: float
    left_m: float
    right_m: float
    obstacle: str | None = None      # its name
    obstacle_side: str | None = None  # ahead | left | right
    obstacle_steps: int | None = None
    obstacle_m: float | None = None

    def side(self, name: str) -> int:
        return {"ahead": self.ahead, "left": self.left, "right": self.right}[name]


def to_steps(metres: float, step_m: float) -> int:
    """Whole steps in ``metres`` (rounded down: a person told 3 steps can take 3), at most 255."""
    return int(min(255, max(0, math.floor(metres / step_m + 1e-9))))


def side_of(bearing_rad: float, ahead_deg: float) -> str:
    if abs(bearing_rad) <= math.radians(ahead_deg):
        return "ahead"
    return "left" if bearing_rad > 0 else "right"


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    """Robot-frame points in a frame turned by ``angle`` (rad, + = left)."""
    c, s = math.cos(angle), math.sin(angle)
    out = np.empty_like(points)
    out[:, 0] = points[:, 0] * c + points[:, 1] * s
    out[:, 1] = -points[:, 0] * s + points[:, 1] * c
    return out


def obstacle_points(walkable_xy: np.ndarray | None, objects, max_range_m: float) -> np.ndarray:
    """Guide mode's second obstacle source for safety (robot frame, (N, 2)): where the walkable floor ends
    short of the range (a column walkable as far as the camera sees ends nowhere) and where each named
    obstacle stands. Without a walkable segmentation, the objects alone."""
    pts = [np.array([[ob.x, ob.y] for ob in objects], float).reshape(-1, 2)]
    if walkable_xy is not None and len(walkable_xy):
        xy = np.asarray(walkable_xy, float).reshape(-1, 2)
        pts.append(xy[np.hypot(xy[:, 0], xy[:, 1]) < max_range_m - 1e-6])
    return np.concatenate(pts)


def step_distances(boundary_xy: np.ndarray, obstacle_xy: np.ndarray, objects, *, step_m: float = 0.4,
                   camera_x_m: float = 0.2, half_width_m: float = 0.3, side_deg: float = 45.0,
                   ahead_deg: float = 20.0, max_range_m: float = 8.0, seen_tol_m: float = 0.5) -> Steps:
    """The ``Steps`` of one frame.

    ``boundary_xy``: the scan's boundary points (robot frame, every column: a free column's point
    lies at the end of the range); ``obstacle_xy``: further obstacle points (the obstacle memory's,
    which keeps what left the view); ``objects``: ``NamedObstacle``s.
    """
    pts = np.concatenate([np.asarray(boundary_xy, float).reshape(-1, 2),
                          np.asarray(obstacle_xy, float).reshape(-1, 2)])
    pts = pts - np.array([camera_x_m, 0.0])
    dist = {}
    for name, angle in (("ahead", 0.0), ("left", math.radians(side_deg)), ("right", -math.radians(side_deg))):
        dist[name] = min(max_range_m, free_distance(_rotate(pts, angle), half_width_m, 0.0, 0.0, max_range_m))
    nearest = None
    boundary = np.asarray(boundary_xy, float).reshape(-1, 2)
    if len(boundary):
        bearings = np.arctan2(boundary[:, 1], boundary[:, 0])
        ranges = np.hypot(boundary[:, 0], boundary[:, 1])
    for ob in objects:
        d = math.hypot(ob.x - camera_x_m, ob.y)
        if d > max_range_m:
            continue
        if len(boundary):   # the boundary in its direction must end near it: else it is hidden
            k = int(np.argmin(np.abs(np.remainder(bearings - math.atan2(ob.y, ob.x) + math.pi, 2 * math.pi)
                                     - math.pi)))
            if ranges[k] < math.hypot(ob.x, ob.y) - seen_tol_m:
                continue
        if nearest is None or d < nearest[0]:
            nearest = (d, ob)
    obstacle = {}
    if nearest is not None:
        d, ob = nearest
        obstacle = dict(obstacle=ob.name, obstacle_side=side_of(math.atan2(ob.y, ob.x - camera_x_m), ahead_deg),
                        obstacle_steps=to_steps(d, step_m), obstacle_m=d)
    return Steps(step_m, to_steps(dist["ahead"], step_m), to_steps(dist["left"], step_m),
                 to_steps(dist["right"], step_m), dist["ahead"], dist["left"], dist["right"], **obstacle)
