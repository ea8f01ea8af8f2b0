"""The rolling local costmap: what the planner may drive through, in the odometry frame.

A square window (``planner.costmap_size_m`` at ``resolution_m``) follows the
robot, axis-aligned in the odometry frame, and is rebuilt every frame from
the obstacle points the loop holds (this frame's virtual scan plus the
obstacle memory, hallnav.edge.memory.ObstacleMemory) -- Nav2's obstacle and
inflation layers, for a camera:

* lethal: within ``lethal_m`` (the safety corridor's half width) of an
  obstacle point: the robot's centre there would put the point inside the
  corridor the protective stop checks;
* inflation: ``inflation_m`` beyond that the cost falls from
  ``1 + inflation_cost`` to 1, so a path keeps to the middle of the free space;
* unknown: floor the camera has not seen since the window last moved over it
  is not planned through (``unknown_cost: null``, the default), or costs
  ``unknown_cost`` more than seen floor. The camera looks ahead only: beside a
  stretch of wall it has not seen, a path through unknown floor leaves the
  hallway, round furniture that blocks it;
* the previous path: cells along it cost ``path_bias`` less than elsewhere, so
  two near-equal ways round an obstacle do not swap from frame to frame.

Every cost is >= 1, so the octile heuristic stays admissible for the A*
(hallnav.shared.gridplan).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from hallnav.edge.config import PlannerConfig

FALLBACK_COS = math.cos(math.radians(45.0))   # the fallback goal: this near the wanted goal's direction


class RollingCostmap:
    """The window, its layers and the conversions between odometry metres and cells."""

    def __init__(self, cfg: PlannerConfig, lethal_m: float) -> None:
        self.cfg = cfg
        self.res = cfg.resolution_m
        self.n = int(round(cfg.costmap_size_m / self.res))
        self.lethal_m = lethal_m
        self.origin = np.zeros(2)  # odometry (x, y) of cell (0, 0)'s corner
        self.seen = np.zeros((self.n, self.n), dtype=np.uint8)
        self.cost = np.ones((self.n, self.n), dtype=np.float32)
        self.lethal = np.zeros((self.n, self.n), dtype=bool)
        self._placed = False
        self._previous: np.ndarray | None = None  # the last path, odometry metres

    # -- coordinates -------------------------------------------------------------------

    def to_cell(self, xy) -> tuple[int, int]:
        """(row, col) of an odometry point; row follows y, col follows x."""
        c = (np.asarray(xy, dtype=float) - self.origin) / self.res
        return int(math.floor(c[1])), int(math.floor(c[0]))

    def to_xy(self, cells: np.ndarray) -> np.ndarray:
        """Odometry (x, y) of cell centres, (N, 2) from (N, 2) (row, col)."""
        cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        return self.origin + (cells[:, ::-1] + 0.5) * self.res

    def inside(self, cell: tuple[int, int]) -> bool:
        return 0 <= cell[0] < self.n and 0 <= cell[1] < self.n

    # -- the per-frame update -------------------------------------------------------------

    def update(self, pose: tuple[float, float, float], obstacles: np.ndarray, view: np.ndarray | None) -> None:
        """Rebuild from ``obstacles`` (robot frame, (N, 2)); ``view``: the scan's end points (robot
        frame), whose fan from the camera is floor seen this frame."""
        x, y, th = pose
        self._follow(x, y)
        c, s = math.cos(th), math.sin(th)
        rot = np.array([[c, s], [-s, c]])  # robot frame -> odometry frame: p @ rot + (x, y)
        if view is not None and len(view):
            fan = np.vstack([[0.0, 0.0], np.asarray(view, dtype=float).reshape(-1, 2)]) @ rot + (x, y)
            px = np.round((fan - self.origin) / self.res * 4.0).astype(np.int32)  # 2 fractional bits
            cv2.fillPoly(self.seen, [px], 1, lineType=cv2.LINE_8, shift=2)
        free = np.full((self.n, self.n), 255, dtype=np.uint8)
        pts = np.asarray(obstacles, dtype=float).reshape(-1, 2)
        if pts.size:
            cells = np.floor(((pts @ rot + (x, y)) - self.origin) / self.res).astype(np.int64)
            ok = (cells[:, 0] >= 0) & (cells[:, 0] < self.n) & (cells[:, 1] >= 0) & (cells[:, 1] < self.n)
            free[cells[ok, 1], cells[ok, 0]] = 0
        # Metres from each cell's centre to the nearest obstacle cell (exact Euclidean on the grid).
        dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * self.res
        cfg = self.cfg
        over = np.clip((dist - self.lethal_m) / max(cfg.inflation_m, 1e-6), 0.0, 1.0)
        cost = 1.0 + cfg.inflation_cost * (1.0 - over) ** 2
        unseen = self.seen == 0
        if cfg.unknown_cost is not None:
            cost += np.where(unseen, cfg.unknown_cost, 0.0)
        if cfg.path_bias > 0.0:
            cost += cfg.path_bias
            if self._previous is not None and len(self._previous) > 1:
                mask = np.zeros((self.n, self.n), dtype=np.uint8)
                line = np.round((self._previous - self.origin) / self.res * 4.0).astype(np.int32)
                cv2.polylines(mask, [line], False, 1, thickness=max(1, int(round(0.3 / self.res))), shift=2)
                cost -= np.where(mask > 0, cfg.path_bias, 0.0)
        self.lethal = dist <= self.lethal_m
        if cfg.unknown_cost is None:
            self.lethal |= unseen
        cost[self.lethal] = np.inf
        self.cost = cost.astype(np.float32)

    def remember_path(self, path_xy: np.ndarray | None) -> None:
        self._previous = None if path_xy is None else np.asarray(path_xy, dtype=float)

    def _follow(self, x: float, y: float) -> None:
        """Keep the robot within a quarter of the window of its centre; shift the seen layer by whole cells."""
        half = self.n * self.res / 2.0
        centre = self.origin + half
        if self._placed and max(abs(x - centre[0]), abs(y - centre[1])) < half / 2.0:
            return
        new = np.floor((np.array([x, y]) - half) / self.res) * self.res
        if not self._placed:
            self.origin, self._placed = new, True
            return
        dc, dr = (int(round(v)) for v in (new - self.origin) / self.res)
        shifted = np.zeros_like(self.seen)
        n = self.n
        src_r, dst_r = slice(max(dr, 0), n + min(dr, 0)), slice(max(-dr, 0), n + min(-dr, 0))
        src_c, dst_c = slice(max(dc, 0), n + min(dc, 0)), slice(max(-dc, 0), n + min(-dc, 0))
        if abs(dr) < n and abs(dc) < n:
            shifted[dst_r, dst_c] = self.seen[src_r, src_c]
        self.seen = shifted
        self.origin = new

    # -- for the planner ------------------------------------------------------------------

    def free_goal(self, candidates_xy: np.ndarray, reachable_from: tuple[int, int] | None = None
                  ) -> tuple[int, int] | None:
        """The first candidate point (odometry) that lies inside the window on a non-lethal cell and, with
        ``reachable_from`` (a non-lethal cell), in the free space connected to it: a free pocket behind a
        person or beside a wall is no goal (A* would find no way there and the robot would wait for
        nothing while another candidate is open)."""
        label = None
        if reachable_from is not None:
            _, labels = cv2.connectedComponents((~self.lethal).view(np.uint8), connectivity=8)
            label = labels[reachable_from]
        candidates = np.asarray(candidates_xy, dtype=float).reshape(-1, 2)
        for p in candidates:
            cell = self.to_cell(p)
            if self.inside(cell) and not self.lethal[cell] and (label is None or labels[cell] == label):
                return cell
        if reachable_from is None or not len(candidates):
            return None
        # None of them: the reachable cell nearest the first (the goal wanted), no nearer the robot along the
        # way than the nearest candidate and within 45 deg of it, if it gets the robot min_progress_m nearer
        # the goal -- round the side of a table group wider than the candidates' fan; not up to a row of
        # chairs across the hallway, and not off sideways, where the goal point follows the turning camera.
        start = self.to_xy(np.array([reachable_from]))[0]
        way = candidates[0] - start
        norm = float(np.hypot(*way))
        if norm < 1e-9:
            return None
        way /= norm
        rows, cols = np.nonzero(labels == label)
        xy = self.to_xy(np.column_stack([rows, cols]))
        along = (xy - start) @ way
        ahead = (along >= float(np.min((candidates - start) @ way))) & \
            (along >= FALLBACK_COS * np.hypot(xy[:, 0] - start[0], xy[:, 1] - start[1]))
        if not ahead.any():
            return None
        d2 = np.where(ahead, np.sum((xy - candidates[0]) ** 2, axis=1), np.inf)
        k = int(np.argmin(d2))
        if norm - math.sqrt(float(d2[k])) < self.cfg.min_progress_m:
            return None
        return int(rows[k]), int(cols[k])
