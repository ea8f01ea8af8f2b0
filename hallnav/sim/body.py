"""The simulated robot base: a unicycle with speed/acceleration limits that collides, never tunnels.

Commands are clamped to ``max_v``/``max_w`` and reached under ``max_accel`` /
``max_alpha``. Motion is integrated exactly for a unicycle (arc) in sub-steps
of at most 2 cm / 2 degrees; before each sub-step is accepted, the disc of
``radius_m`` is checked against the walkway raster (walls, grass) and every
obstacle. On contact the body stops at the last free sub-pose (refined by
bisection to ~1 mm), its velocities drop to zero and ``StepResult`` says what
it hit; the robot is never inside a wall or a person afterwards.

Odometry is what the base's wheel encoders would say: ``odometry_m`` (distance
travelled) and ``odometry_yaw`` (heading, unwrapped). With ``OdometryError``
they drift from the truth as a real base's do -- a wheel-scale error drawn
once per run, slip that grows with the square root of the distance, a
rotation-scale error and a heading random walk -- from their own seed, so the
same seed drifts the same way. Without one they are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.sim.world import World


@dataclass(frozen=True)
class BodyConfig:
    radius_m: float = 0.3
    max_v: float = 1.2  # m/s (reverse limited to the same)
    max_w: float = 1.5  # rad/s
    max_accel: float = 1.0  # m/s^2
    max_alpha: float = 3.0  # rad/s^2

    def __post_init__(self) -> None:
        for name in ("radius_m", "max_v", "max_w", "max_accel", "max_alpha"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"body {name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class OdometryError:
    """How far wheel odometry drifts; the defaults are those of a small differential-drive base
    with wheel encoders and no gyro (TurtleBot-class: about 1-2 % of distance, a few degrees per 10 m)."""

    scale_sigma: float = 0.01  # systematic distance scale error (tyre radius, load), drawn once per run
    slip_sigma: float = 0.02  # random distance error, metres per sqrt(metre) travelled
    yaw_scale_sigma: float = 0.01  # systematic rotation scale error (effective wheel base)
    yaw_walk_deg: float = 0.8  # random heading error, degrees per sqrt(metre) travelled
    seed: int = 0

    LIMITS = {"scale_sigma": 0.5, "slip_sigma": 0.5, "yaw_scale_sigma": 0.5, "yaw_walk_deg": 45.0}

    def __post_init__(self) -> None:
        for name, hi in self.LIMITS.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= hi:
                raise ValueError(f"odometry error {name} must be a number 0..{hi:g}, got {v!r}")


class _Odometer:
    """Integrates the measured distance and heading of one run (exact where ``error`` is None)."""

    def __init__(self, error: OdometryError | None, theta: float) -> None:
        self.error = error
        self.rng = np.random.default_rng(error.seed if error else 0)
        self.scale = 1.0 + self.rng.normal(0.0, error.scale_sigma) if error else 1.0
        self.yaw_scale = 1.0 + self.rng.normal(0.0, error.yaw_scale_sigma) if error else 1.0
        self.distance = 0.0
        self.yaw = theta

    def add(self, ds: float, dtheta: float) -> None:
        e = self.error
        if e is None:
            self.distance += ds
            self.yaw += dtheta
            return
        root = math.sqrt(ds)
        self.distance += max(0.0, ds * self.scale + self.rng.normal(0.0, e.slip_sigma * root))
        self.yaw += dtheta * self.yaw_scale + self.rng.normal(0.0, math.radians(e.yaw_walk_deg) * root)


@dataclass
class StepResult:
    collision: bool
    what: str | None = None  # "wall" | "grass" | "person" | "table" | "chair" | "pillar"


def _arc(pose, v: float, w: float, dt: float):
    x, y, th = pose
    if abs(w) < 1e-9:
        return (x + v * dt * math.cos(th), y + v * dt * math.sin(th), th)
    th2 = th + w * dt
    r = v / w
    return (x + r * (math.sin(th2) - math.sin(th)), y - r * (math.cos(th2) - math.cos(th)),
            math.atan2(math.sin(th2), math.cos(th2)))


class RobotBody:
    """Pose, velocities, odometry and contact state of one robot in a world."""

    def __init__(self, world: World, pose, config: BodyConfig = BodyConfig(),
                 odometry_error: OdometryError | None = None):
        self.world = world
        self.config = config
        x, y, th = (float(v) for v in pose)
        self.pose = (x, y, math.atan2(math.sin(th), math.cos(th)))
        self.v = 0.0
        self.w = 0.0
        self.collided = False
        self.last_hit: str | None = None
        self.true_odometry_m = 0.0  # distance really travelled
        self._odometer = _Odometer(odometry_error, self.pose[2])
        hit = self._hit(self.pose, ())
        if hit is not None:
            raise ValueError(f"start pose ({x:.2f}, {y:.2f}) is not free for a {config.radius_m} m robot: {hit}")

    def _hit(self, pose, obstacles) -> str | None:
        r = self.config.radius_m
        xy = (pose[0], pose[1])
        if float(self.world.clearance(xy)) < r:
            grass = self.world._lookup(self.world.grass, _probe(self.world, xy, r))
            return "grass" if bool(grass) else "wall"
        for ob in self.world.static_obstacles:
            if math.hypot(xy[0] - ob.xy[0], xy[1] - ob.xy[1]) < r + ob.radius:
                return ob.kind
        for ob in obstacles:
            if math.hypot(xy[0] - ob.xy[0], xy[1] - ob.xy[1]) < r + ob.radius:
                return getattr(ob, "kind", "obstacle")
        return None

    def step(self, v_cmd: float, w_cmd: float, dt: float, obstacles=()) -> StepResult:
        """Apply a velocity command for ``dt`` seconds; returns whether (and what) it hit."""
        for name, val in (("v_cmd", v_cmd), ("w_cmd", w_cmd), ("dt", dt)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ValueError(f"{name} must be a finite number, got {val!r}")
        if dt < 0:
            raise ValueError(f"dt must be >= 0 seconds, got {dt!r}")
        cfg = self.config
        v_cmd = max(-cfg.max_v, min(cfg.max_v, float(v_cmd)))
        w_cmd = max(-cfg.max_w, min(cfg.max_w, float(w_cmd)))
        self.v += max(-cfg.max_accel * dt, min(cfg.max_accel * dt, v_cmd - self.v))
        self.w += max(-cfg.max_alpha * dt, min(cfg.max_alpha * dt, w_cmd - self.w))
        # A person walking into a standing robot is a collision too.
        hit = self._hit(self.pose, obstacles)
        if hit is not None:
            return self._stop(hit)
        n = max(1, int(math.ceil(max(abs(self.v) * dt / 0.02, abs(self.w) * dt / math.radians(2.0)))))
        h = dt / n
        for _ in range(n):
            nxt = _arc(self.pose, self.v, self.w, h)
            hit = self._hit(nxt, obstacles)
            if hit is not None:
                lo, hi = 0.0, h  # bisection: lo is free, hi is not
                for _ in range(12):
                    mid = (lo + hi) / 2
                    if self._hit(_arc(self.pose, self.v, self.w, mid), obstacles) is None:
                        lo = mid
                    else:
                        hi = mid
                final = _arc(self.pose, self.v, self.w, lo)
                self._moved(abs(self.v) * lo, self.w * lo)
                self.pose = final
                return self._stop(hit)
            self._moved(abs(self.v) * h, self.w * h)
            self.pose = nxt
        self.collided = False
        self.last_hit = None
        return StepResult(False, None)

    @property
    def odometry_m(self) -> float:
        """Distance travelled as the wheel encoders measure it."""
        return self._odometer.distance

    @property
    def odometry_yaw(self) -> float:
        """Heading as the wheel encoders integrate it (radians, unwrapped, from the start pose's)."""
        return self._odometer.yaw

    def _moved(self, ds: float, dtheta: float) -> None:
        self.true_odometry_m += ds
        self._odometer.add(ds, dtheta)

    def _stop(self, what: str) -> StepResult:
        self.v = 0.0
        self.w = 0.0
        self.collided = True
        self.last_hit = what
        return StepResult(True, what)


def _probe(world: World, xy, r: float):
    """A non-walkable point just beyond the body's rim (to name what was hit): the most blocked ring direction."""
    best, best_clear = xy, math.inf
    for k in range(32):
        a = k * math.pi / 16
        p = (xy[0] + (r + 0.05) * math.cos(a), xy[1] + (r + 0.05) * math.sin(a))
        clear = float(world.clearance(p))
        if clear < best_clear:
            best, best_clear = p, clear
    return best
