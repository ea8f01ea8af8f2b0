"""Local planning and path tracking: paper B's A* on the rolling costmap, then regulated pure pursuit.

Each frame, while the route executor asks to follow a hallway:

1. a local goal ``goal_distance_m`` ahead along the bearing the executor
   chose (the network's goal point, blended with the map's heading of the
   hallway); if that cell is lethal, the nearest free point beside or short
   of it;
2. paper B's A* (hallnav.shared.gridplan: alpha-weighted g, octile h) from the
   robot's cell to it on the costmap (hallnav.edge.costmap); a robot whose
   centre is inside inflated space plans from the nearest free cell;
3. regulated pure pursuit along the path (Nav2's controller): a carrot
   ``lookahead`` ahead, the arc through it, slower on tight arcs and near
   obstacles (``slow_near_m``), a turn in place first when the path starts
   more than ``rotate_to_heading_deg`` off.

No path: the robot stops and waits for the way to clear (paper A: a person
in the way walks on), replanning every frame; after ``wait_s`` it turns in
place to look either side (``look_deg``), which brings the floor beside it
back into view (the memory's ghosts clear, a gap shows); after
``blocked_report_s`` without a path it reports the hallway ``blocked`` once,
and keeps waiting and replanning -- the mission service plans around it.
The robot never reverses here (``drive.max_reverse_mps`` is 0 by default), so
backing off is not one of the recoveries.

Pure: no I/O, no clock; the loop passes ``now``, the odometry pose and the
obstacles. What it returns goes through the safety rules and the velocity
limiter before the drive, like every other command.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hallnav.edge.config import ControlConfig, PlannerConfig, SafetyConfig
from hallnav.edge.costmap import RollingCostmap
from hallnav.edge.safety import free_distance, stopping_distance
from hallnav.shared import gridplan

EPISODE_CLEAR_S, EPISODE_CLEAR_M = 1.5, 0.5
CLEAR_TURN_DEG = 90.0

TRACKING, ROTATING, WAITING, LOOKING, BLOCKED = "tracking", "rotating", "waiting", "looking", "blocked"


@dataclass(frozen=True)
class Motion:
    """What local control asks for this frame."""

    v: float
    w: float
    state: str  # TRACKING | ROTATING | WAITING | LOOKING | BLOCKED
    reason: str = ""
    events: list[tuple[str, str]] = field(default_factory=list)
    path: np.ndarray | None = None  # odometry (x, y), robot first
    plan_ms: float = 0.0


def _rotate(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Odometry points -> robot frame."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    d = np.asarray(points, dtype=float).reshape(-1, 2) - (x, y)
    return np.column_stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c])


_SIDES = np.array([0.0, 0.3, -0.3, 0.6, -0.6, 0.9, -0.9, 1.2, -1.2])


def _goal_offsets(reach: float) -> np.ndarray:
    """Local goal candidates (along, left) in the bearing's frame: straight on first, then beside, then shorter."""
    along = np.arange(reach, min(reach, 1.0) - 0.01, -0.5)
    return np.column_stack([np.repeat(along, len(_SIDES)), np.tile(_SIDES, len(along))])


def _point_at_distance(path: np.ndarray, distance: float) -> np.ndarray:
    """The first point of a polyline (robot frame, robot first) ``distance`` from the robot, or its end."""
    r = np.hypot(path[:, 0], path[:, 1])
    beyond = np.flatnonzero(r >= distance)
    if beyond.size == 0:
        return path[-1]
    k = int(beyond[0])
    if k == 0:
        return path[0]
    a, b = path[k - 1], path[k]  # the segment crossing the circle: solve |a + t (b - a)| = distance
    d = b - a
    qa, qb, qc = float(d @ d), 2.0 * float(a @ d), float(a @ a) - distance * distance
    t = (-qb + math.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa) if qa > 0 else 0.0
    return a + min(max(t, 0.0), 1.0) * d


class LocalController:
    """Costmap + A* + regulated pure pursuit + the bounded recoveries; see the module docstring."""

    def __init__(self, planner: PlannerConfig, control: ControlConfig, safety: SafetyConfig) -> None:
        self.cfg = planner
        self.control = control
        self.safety = safety
        self.costmap = RollingCostmap(planner, lethal_m=safety.corridor_half_width_m + planner.lethal_margin_m)
        self._no_path_since: float | None = None
        self._path_since: float | None = None  # a path again, since (within a no-path episode)
        self._path_from = (0.0, 0.0)
        self._clear_sign, self._clear_from = 0.0, 0.0  # turning in place until an arc is free: which way, from
        self._turn_sign = 0.0  # turning in place toward the path: which way (kept until it tracks again)
        self._look_from: float | None = None
        self._look_sign = 1.0
        self._announced: set[str] = set()
        self.last: Motion | None = None
        gridplan.warm()

    # -- inputs --------------------------------------------------------------------------

    def observe(self, pose: tuple[float, float, float], obstacles: np.ndarray, view: np.ndarray | None) -> None:
        """A new perception: rebuild the costmap (robot-frame obstacles and scan end points)."""
        self.costmap.update(pose, obstacles, view)

    def reset(self) -> None:
        """Not following any more (a turn, a stop, teleop): the wait and the recoveries start again."""
        self._no_path_since, self._look_from, self._path_since = None, None, None
        self._clear_sign = self._turn_sign = 0.0
        self._announced.clear()
        self.costmap.remember_path(None)

    # -- one frame --------------------------------------------------------------------------

    def follow(self, now: float, pose: tuple[float, float, float], bearing: float, v_des: float,
               v_now: float = 0.0, goal_m: float | None = None, obstacles: np.ndarray | None = None) -> Motion:
        """Plan toward ``bearing`` (rad, robot frame) and track the path; see the module docstring.
        ``goal_m``: the local goal is no further than this (the approach to an intersection centre).
        ``obstacles`` (robot frame): an arc the protective stop would refuse is not asked for -- the robot
        turns toward the path in place instead, or, with the path straight ahead, it has none."""
        reach = self.cfg.goal_distance_m if goal_m is None else min(self.cfg.goal_distance_m, max(goal_m, 0.3))
        path, plan_ms = self._plan(pose, bearing, reach)
        v = w = error = 0.0
        state = WAITING
        if path is not None:
            v, w, state, error = self._track(_rotate(self._shortcut(path), pose), v_des, v_now)
            if state == ROTATING:
                # Once turning toward the path, on the same way until it tracks: a path that flips from one side
                # of an obstacle to the other as the turn brings each into view would hold it turning to and fro.
                self._turn_sign = self._turn_sign or math.copysign(1.0, w)
                w = self._turn_sign * abs(w)
            else:
                self._turn_sign = 0.0
            if v > 0.0 and obstacles is not None:
                v, w = self._near(obstacles, v, w)
            if v > 0.0 and obstacles is not None and self._refused(obstacles, v, w, v_now):
                # Turn in place toward the path's side until an arc is free (an obstacle close ahead leaves the
                # corridor only once the robot faces past it); up to CLEAR_TURN_DEG, then it has no path.
                if self._clear_sign == 0.0:
                    self._clear_sign, self._clear_from = (1.0 if error >= 0.0 else -1.0), pose[2]
                turned = abs(math.remainder(pose[2] - self._clear_from, 2 * math.pi))
                if turned < math.radians(CLEAR_TURN_DEG):
                    v, w, state = 0.0, self._clear_sign * self.control.turn_rate_radps, ROTATING
                else:
                    path = None
            else:
                self._clear_sign = 0.0
        if path is None:
            motion = self._no_path(now, pose, bearing)
            self.last = Motion(motion.v, motion.w, motion.state, motion.reason, motion.events, None, plan_ms)
            return self.last
        self._end_episode(now, pose)
        self.costmap.remember_path(path)
        self.last = Motion(v, w, state, "", [], path, plan_ms)
        return self.last

    def _near(self, obstacles: np.ndarray, v: float, w: float) -> tuple[float, float]:
        """Regulated by proximity (Nav2's cost-regulated scaling): with an obstacle nearer the body than
        ``slow_near_m`` beside or ahead of its centre, the speed scales down with the gap, along the same arc.
        Someone walking up beside the robot can step into the floor under the camera, which it cannot see."""
        near = self.cfg.slow_near_m
        ahead = obstacles[obstacles[:, 0] > 0.0] if near > 0.0 and len(obstacles) else obstacles[:0]
        if not len(ahead):
            return v, w
        gap = float(np.sqrt(np.min(ahead[:, 0] ** 2 + ahead[:, 1] ** 2))) - self.safety.robot_width_m / 2
        if gap >= near:
            return v, w
        slow = max(v * max(gap, 0.0) / near, min(v, self.safety.creep_mps))
        return slow, w * slow / v

    def _refused(self, obstacles: np.ndarray, v: float, w: float, v_now: float) -> bool:
        """Whether the protective stop (hallnav.edge.safety's obstacle rule) would stop this arc."""
        curvature = w / max(v, self.safety.creep_mps)
        free = free_distance(obstacles, self.safety.corridor_half_width_m, curvature, self.safety.robot_width_m / 2)
        return free < stopping_distance(max(v_now, min(v, self.safety.creep_mps)), self.safety) + 0.1

    def _end_episode(self, now: float, pose) -> None:
        """A path again: the no-path episode (its wait, look and report) ends once the path has held for
        ``EPISODE_CLEAR_S`` or the robot has driven ``EPISODE_CLEAR_M`` -- a path that flickers in for a
        frame while it turns to look is not a way through."""
        if self._no_path_since is None:
            return
        if self._path_since is None:
            self._path_since, self._path_from = now, (pose[0], pose[1])
        moved = math.hypot(pose[0] - self._path_from[0], pose[1] - self._path_from[1])
        if now - self._path_since >= EPISODE_CLEAR_S or moved >= EPISODE_CLEAR_M:
            self._no_path_since, self._look_from, self._path_since = None, None, None
            self._announced.clear()

    def _plan(self, pose, bearing: float, reach: float) -> tuple[np.ndarray | None, float]:
        t0 = time.perf_counter()
        cm = self.costmap
        x, y, th = pose
        heading = th + bearing
        u = np.array([math.cos(heading), math.sin(heading)])
        n = np.array([-u[1], u[0]])
        offsets = _goal_offsets(reach)
        goals = (x, y) + offsets[:, :1] * u + offsets[:, 1:] * n
        start = cm.to_cell((x, y))
        path = None
        if cm.inside(start):
            begin = self._escape(start) if cm.lethal[start] else start
            goal = None if begin is None else cm.free_goal(goals, reachable_from=begin)
            if begin is not None and goal is not None:
                found = gridplan.astar(cm.cost, begin, goal, self.cfg.alpha, self.cfg.heuristic)
                if found is not None:
                    cells = found.cells if begin == start else np.vstack([[start], found.cells])
                    path = cm.to_xy(cells)
        return path, (time.perf_counter() - t0) * 1000.0

    def _escape(self, start: tuple[int, int]) -> tuple[int, int] | None:
        """The nearest non-lethal cell within ``escape_m`` of a start in lethal space, or None."""
        cm = self.costmap
        k = int(round(self.cfg.escape_m / cm.res))
        r0, c0 = max(start[0] - k, 0), max(start[1] - k, 0)
        window = cm.lethal[r0:start[0] + k + 1, c0:start[1] + k + 1]
        rows, cols = np.nonzero(~window)
        if rows.size == 0:
            return None
        d2 = (rows + r0 - start[0]) ** 2 + (cols + c0 - start[1]) ** 2
        i = int(np.argmin(d2))
        if d2[i] > k * k:
            return None
        return int(rows[i] + r0), int(cols[i] + c0)

    def _shortcut(self, path: np.ndarray) -> np.ndarray:
        """The path from the farthest of its points the robot can drive to in a straight line no
        nearer to obstacles than the path itself goes: a grid path is straight-then-diagonal, and
        a carrot on its straight part would steer late."""
        cm = self.costmap
        if len(path) < 3:
            return path
        idx = np.arange(2, len(path), 2)
        cells = np.floor((path - cm.origin) / cm.res).astype(np.int64)
        path_cost = cm.cost[cells[:, 1].clip(0, cm.n - 1), cells[:, 0].clip(0, cm.n - 1)]
        worst_so_far = np.maximum.accumulate(np.where(np.isfinite(path_cost), path_cost, 0.0))
        t = np.linspace(0.0, 1.0, max(int(np.hypot(*(path[-1] - path[0])) / cm.res) + 2, 4))
        lines = path[0] + t[None, :, None] * (path[idx] - path[0])[:, None, :]  # (J, T, 2)
        lc = np.floor((lines - cm.origin) / cm.res).astype(np.int64).clip(0, cm.n - 1)
        line_cost = cm.cost[lc[..., 1], lc[..., 0]].max(axis=1)
        # Never through more than the first quarter of the inflation: in a narrow gap the grid path keeps
        # to the middle, and a straight line to a point beyond it would take the robot to its edge.
        base = 1.0 + self.cfg.path_bias
        limit = np.maximum(np.minimum(worst_so_far[idx], base + 0.25 * self.cfg.inflation_cost), base)
        ok = np.flatnonzero(line_cost <= limit + 1e-3)
        if ok.size == 0:
            return path
        j = int(idx[ok[-1]])
        return np.vstack([path[:1], path[j:]])

    def _lookahead(self, v_now: float) -> float:
        cfg = self.cfg
        return min(max(abs(v_now) * cfg.lookahead_time_s, cfg.min_lookahead_m), cfg.max_lookahead_m)

    def _track(self, path_robot: np.ndarray, v_des: float, v_now: float) -> tuple[float, float, str, float]:
        """Regulated pure pursuit on a robot-frame path."""
        cfg = self.cfg
        look = self._lookahead(v_now)
        carrot = _point_at_distance(path_robot, look)
        d = float(math.hypot(carrot[0], carrot[1]))
        max_w = self.control.max_turn_rate_radps
        if d < 1e-6:
            return 0.0, 0.0, TRACKING, 0.0
        error = math.atan2(carrot[1], carrot[0])
        if abs(error) > math.radians(cfg.rotate_to_heading_deg):
            return 0.0, math.copysign(self.control.turn_rate_radps, error), ROTATING, error
        curvature = 2.0 * carrot[1] / (d * d)
        v = v_des
        if abs(curvature) > 1e-9:
            radius = 1.0 / abs(curvature)
            if radius < cfg.min_turn_radius_m:  # regulated: slower on a tight arc
                v *= radius / cfg.min_turn_radius_m
        v = max(v, min(v_des, self.safety.creep_mps))
        w = v * curvature
        if abs(w) > max_w:
            w = math.copysign(max_w, w)
            v = abs(w / curvature)
        return float(v), float(w), TRACKING, error

    def _no_path(self, now: float, pose, bearing: float) -> Motion:
        cfg = self.cfg
        if self._no_path_since is None:
            self._no_path_since = now
        self._path_since = None
        waited = now - self._no_path_since
        events: list[tuple[str, str]] = []
        if waited >= cfg.blocked_report_s:
            if "blocked" not in self._announced:
                self._announced.add("blocked")
                events.append(("blocked", f"no path within {cfg.costmap_size_m / 2:.0f} m ahead for {waited:.0f} s "
                                          "(waited, then turned to look either side)"))
            return Motion(0.0, 0.0, BLOCKED, f"blocked: no path for {waited:.0f} s; reported, waiting", events)
        if waited < cfg.wait_s or cfg.look_deg <= 0.0:
            return Motion(0.0, 0.0, WAITING, f"blocked: no path for {waited:.1f} s, waiting for the way to clear")
        yaw = pose[2]
        if self._look_from is None:
            self._look_from, self._look_sign = yaw + bearing, 1.0
            if "look" not in self._announced:
                self._announced.add("look")
                events.append(("recovery", f"no path for {waited:.0f} s: turning to look "
                                           f"{cfg.look_deg:.0f} deg either side"))
        elif math.remainder(yaw - self._look_from, 2 * math.pi) * self._look_sign > math.radians(cfg.look_deg):
            self._look_sign = -self._look_sign
        return Motion(0.0, self._look_sign * self.control.turn_rate_radps * 0.5, LOOKING,
                      f"blocked: no path for {waited:.0f} s, turning to look", events)
