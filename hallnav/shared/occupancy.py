"""Occupancy-grid maps in ROS ``map_server``'s format, and metric paths across them.

A map of an open area or a floor plan is a grayscale image (PGM or PNG) and a
YAML file beside it, exactly as ``map_server`` / nav2's map server read them::

    image: plaza.pgm          # relative to this YAML file
    resolution: 0.1           # metres per pixel
    origin: [-5.0, -5.0, 0.0] # world pose of the image's lower-left pixel; yaw must be 0
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    mode: trinary             # the only mode hallnav reads

Each pixel's occupancy probability is ``p = (255 - value) / 255`` (``value /
255`` with ``negate: 1``); ``p > occupied_thresh`` is occupied, ``p <
free_thresh`` free, anything between unknown. Row 0 of the image is the top
of the map (largest y): the origin is the lower-left corner of the bottom-left
pixel, so cell (row, col) has its centre at ``x = origin_x + (col + 0.5) *
res``, ``y = origin_y + (rows - 1 - row + 0.5) * res``.

``OccupancyGrid.inflate`` turns the grid into a cost grid for
``gridplan.astar`` (lethal within the robot's radius of an obstacle, a soft
falloff beyond, so a path keeps off the walls), and ``plan_path`` plans a
metric path with paper B's A* and returns it as waypoints in metres.

Usage::

    from hallnav.shared.occupancy import load_occupancy, plan_path

    grid = load_occupancy("deploy/maps/plaza_occupancy.yaml")
    path = plan_path(grid, (2.0, 10.0), (28.0, 10.0), robot_radius_m=0.35)
    if path is not None:
        print(len(path), path_length(path))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

FREE = 0
OCCUPIED = 100
UNKNOWN = -1

LETHAL = np.inf  # gridplan.LETHAL; gridplan (numba) is imported only to plan, as every map loader imports this
KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
DEFAULTS: dict[str, Any] = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary"}


class OccupancyError(ValueError):
    """An occupancy map is invalid; the message is one line naming the file, the key and what was expected."""


@dataclass(frozen=True)
class OccupancySpec:
    """A validated map_server YAML: everything but the decoded image (``load`` reads that)."""

    source: Path  # the YAML file
    image: Path  # resolved against the YAML's folder
    resolution: float
    origin: tuple[float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196

    def load(self) -> OccupancyGrid:
        """Decode the image and classify every pixel by map_server's trinary rule."""
        import cv2

        raw = cv2.imread(str(self.image), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise OccupancyError(f"{self.source}: image: cannot decode {self.image} (expected a PGM or PNG)")
        if raw.dtype != np.uint8:
            raise OccupancyError(f"{self.source}: image: {self.image} has {raw.dtype} pixels (expected 8-bit)")
        if raw.ndim == 3:  # map_server averages the colour channels (alpha is not occupancy)
            raw = raw[:, :, :3].mean(axis=2)
        return classify(np.asarray(raw), self.resolution, self.origin, self.negate, self.occupied_thresh,
                        self.free_thresh, str(self.source))


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Cells FREE (0), OCCUPIED (100) or UNKNOWN (-1); row 0 is the top (largest y), as in the image."""

    cells: np.ndarray  # (rows, cols) int8
    resolution: float  # metres per cell
    origin: tuple[float, float]  # world (x, y) of the lower-left corner of the bottom-left cell
    source: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.cells.shape[0]), int(self.cells.shape[1])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) in metres."""
        rows, cols = self.shape
        x0, y0 = self.origin
        return x0, y0, x0 + cols * self.resolution, y0 + rows * self.resolution

    def world_to_cell(self, xy: Any) -> np.ndarray:
        """(row, col) int of the cell holding each world point (may lie off the grid: see ``contains``)."""
        p = np.asarray(xy, dtype=float)
        col = np.floor((p[..., 0] - self.origin[0]) / self.resolution)
        up = np.floor((p[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([self.shape[0] - 1 - up, col], axis=-1).astype(np.int64)

    def cell_to_world(self, rc: Any) -> np.ndarray:
        """World (x, y) of each cell's centre."""
        c = np.asarray(rc, dtype=float)
        x = self.origin[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (self.shape[0] - 1 - c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains(self, xy: Any) -> bool:
        row, col = (int(v) for v in self.world_to_cell(xy))
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1]

    def clearance(self, unknown_is_obstacle: bool = True) -> np.ndarray:
        """Metres from each cell's centre to the nearest obstacle cell's edge (negative inside one)."""
        import cv2

        obstacle = self.cells == OCCUPIED
        if unknown_is_obstacle:
            obstacle |= self.cells == UNKNOWN
        if not obstacle.any():
            return np.full(self.shape, np.inf)
        free = np.where(obstacle, 0, 255).astype(np.uint8)
        dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(float)
        return dist * self.resolution - 0.5 * self.resolution

    def inflate(self, radius_m: float, falloff_m: float = 1.0, falloff_cost: float = 3.0,
                unknown_cost: float | None = None) -> np.ndarray:
        """A cost grid for ``gridplan.astar``: inf (lethal) on obstacles and within ``radius_m`` of one.

        Beyond the radius the cost falls from ``1 + falloff_cost`` to 1 over ``falloff_m`` (quadratically,
        as the edge's costmap does), so paths keep clear of walls where there is room. Unknown cells are
        obstacles (lethal, and inflated) unless ``unknown_cost`` is given: then they are passable at that
        much extra cost per cell and not inflated.
        """
        if not (math.isfinite(radius_m) and radius_m >= 0.0):
            raise ValueError(f"radius_m must be >= 0 m, got {radius_m}")
        if not (math.isfinite(falloff_m) and falloff_m >= 0.0):
            raise ValueError(f"falloff_m must be >= 0 m, got {falloff_m}")
        if not (math.isfinite(falloff_cost) and falloff_cost >= 0.0):
            raise ValueError(f"falloff_cost must be >= 0, got {falloff_cost}")
        if unknown_cost is not None and not (math.isfinite(unknown_cost) and unknown_cost >= 0.0):
            raise ValueError(f"unknown_cost must be >= 0 or None (lethal), got {unknown_cost}")
        clear = self.clearance(unknown_is_obstacle=unknown_cost is None)
        over = np.clip((clear - radius_m) / max(falloff_m, 1e-9), 0.0, 1.0)
        cost = 1.0 + falloff_cost * (1.0 - over) ** 2
        if unknown_cost is not None:
            cost += np.where(self.cells == UNKNOWN, unknown_cost, 0.0)
        cost[clear < radius_m] = LETHAL
        cost[self.cells == OCCUPIED] = LETHAL
        return cost


def classify(values: np.ndarray, resolution: float, origin: tuple[float, float], negate: bool = False,
             occupied_thresh: float = 0.65, free_thresh: float = 0.196, source: str = "") -> OccupancyGrid:
    """map_server's trinary rule on an image of 0..255 values (row 0 = top)."""
    v = np.asarray(values, dtype=float)
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    cells = np.full(v.shape, UNKNOWN, dtype=np.int8)
    cells[p > occupied_thresh] = OCCUPIED
    cells[p < free_thresh] = FREE
    return OccupancyGrid(cells, float(resolution), (float(origin[0]), float(origin[1])), source)


def _number(value: Any, key: str, source: Path, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise OccupancyError(f"{source}: {key}: expected {expected}, got {value!r}")
    return float(value)


def read_spec(path: str | Path) -> OccupancySpec:
    """Read and validate a map_server YAML (the image must exist; it is not decoded)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise OccupancyError(f"{path}: cannot read occupancy map ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else str(path)
        raise OccupancyError(f"{where}: not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(data, dict):
        raise OccupancyError(f"{path}: expected a mapping with keys {', '.join(KEYS)}, got {type(data).__name__}")
    unknown = sorted(str(k) for k in set(data) - set(KEYS))
    if unknown:
        raise OccupancyError(f"{path}: unknown key {unknown[0]!r} (expected: {', '.join(KEYS)})")
    for key in ("image", "resolution", "origin"):
        if key not in data:
            raise OccupancyError(f"{path}: missing key {key!r}")
    values = {**DEFAULTS, **data}

    mode = values["mode"]
    if mode != "trinary":
        raise OccupancyError(f"{path}: mode: only 'trinary' is supported, got {mode!r}")
    image = values["image"]
    if not isinstance(image, str) or not image:
        raise OccupancyError(f"{path}: image: expected an image file name (PGM or PNG), got {image!r}")
    image_path = path.parent / image
    if not image_path.is_file():
        raise OccupancyError(f"{path}: image: file {image_path} does not exist")
    resolution = _number(values["resolution"], "resolution", path, "metres per pixel > 0")
    if resolution <= 0.0:
        raise OccupancyError(f"{path}: resolution: expected metres per pixel > 0, got {resolution}")
    origin = values["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise OccupancyError(f"{path}: origin: expected [x, y, yaw], got {origin!r}")
    ox, oy, yaw = (_number(v, "origin", path, "[x, y, yaw] numbers") for v in origin)
    if yaw != 0.0:
        raise OccupancyError(f"{path}: origin: yaw must be 0 (a rotated map is not supported), got {yaw}")
    negate = values["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise OccupancyError(f"{path}: negate: expected 0 or 1, got {negate!r}")
    occupied = _number(values["occupied_thresh"], "occupied_thresh", path, "a probability 0..1")
    free = _number(values["free_thresh"], "free_thresh", path, "a probability 0..1")
    if not 0.0 <= occupied <= 1.0:
        raise OccupancyError(f"{path}: occupied_thresh: expected a probability 0..1, got {occupied}")
    if not 0.0 <= free <= occupied:
        raise OccupancyError(f"{path}: free_thresh: expected a probability 0..occupied_thresh ({occupied}), "
                             f"got {free}")
    return OccupancySpec(path, image_path, resolution, (ox, oy), bool(negate), occupied, free)


def load_occupancy(path: str | Path) -> OccupancyGrid:
    """Read a map_server YAML and its image."""
    return read_spec(path).load()


def path_length(path: np.ndarray) -> float:
    """Length in metres of an (N, 2) polyline."""
    return float(np.linalg.norm(np.diff(np.asarray(path, dtype=float), axis=0), axis=1).sum())


def _corners(cells: np.ndarray) -> np.ndarray:
    """The cells where the path changes direction (and both ends): the same path, fewer points."""
    if len(cells) <= 2:
        return cells
    step = np.diff(cells, axis=0)
    turn = np.any(step[1:] != step[:-1], axis=1)
    keep = np.concatenate([[True], turn, [True]])
    return cells[keep]


def _nearest_passable(cost: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
    """``cell`` itself unless it and all 8 neighbours are lethal; else the nearest passable cell (or None).

    gridplan lets a path leave a lethal start, so one passable neighbour is enough to plan from ``cell``.
    """
    r, c = cell
    if np.isfinite(cost[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2]).any():
        return cell
    passable = np.isfinite(cost)
    if not passable.any():
        return None
    rows, cols = np.nonzero(passable)
    i = int(np.argmin((rows - r) ** 2 + (cols - c) ** 2))
    return int(rows[i]), int(cols[i])


def plan_path(grid: OccupancyGrid, start_xy: Any, goal_xy: Any, robot_radius_m: float, alpha: float = 0.9,
              cost: np.ndarray | None = None) -> np.ndarray | None:
    """A collision-free path from ``start_xy`` to ``goal_xy`` as (N, 2) waypoints in metres, or None.

    Paper B's A* (``gridplan.astar``) over ``grid.inflate(robot_radius_m)`` (or ``cost``, a grid from
    ``inflate`` computed once for many plans). The start may lie in inflated space, or in an obstacle
    (a robot's place along a hallway is a guess, and it can always leave where it is): the search then
    begins at the nearest passable cell, and the first leg runs straight out to it. The goal may not.
    The waypoints are the path's corners, first the start and last the goal exactly. None where the goal
    is unreachable or lethal; ValueError where either point lies off the grid.
    """
    from hallnav.shared import gridplan

    for name, xy in (("start", start_xy), ("goal", goal_xy)):
        if not grid.contains(xy):
            x0, y0, x1, y1 = grid.extent
            of = f" of {grid.source}" if grid.source else ""
            raise ValueError(f"{name} ({float(xy[0]):.2f}, {float(xy[1]):.2f}) m is off the occupancy grid{of} "
                             f"(x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f})")
    if cost is None:
        cost = grid.inflate(robot_radius_m)
    here = tuple(int(v) for v in grid.world_to_cell(start_xy))
    start = _nearest_passable(cost, (here[0], here[1]))
    if start is None:
        return None
    goal = tuple(int(v) for v in grid.world_to_cell(goal_xy))
    found = gridplan.astar(cost, start, (goal[0], goal[1]), alpha=alpha)
    if found is None:
        return None
    points = grid.cell_to_world(_corners(np.asarray(found.cells)))
    if start == here:
        points[0] = np.asarray(start_xy, dtype=float)
    else:
        points = np.vstack([np.asarray(start_xy, dtype=float), points])
    if len(points) == 1:
        points = np.vstack([points, points])
    points[-1] = np.asarray(goal_xy, dtype=float)
    return points
