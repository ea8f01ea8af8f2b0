"""One simulated robot in one world: the object the edge's sim camera/drive and the demo use.

    sim = Simulation(load_map(default_map_path()), seed=3, pedestrians=10, start=(1, 0.1))
    frame = sim.camera_frame()          # what the camera sees now, labelled
    result = sim.step(0.8, 0.0, 0.05)   # advance crowd and body by 50 ms (lockstep)
    sim.ground_truth()                  # PoseInfo of the body

The caller owns time: ``step(dt)`` advances everything by ``dt``, so a test or a
closed-loop run is reproducible for a given seed, whatever the wall clock does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hallnav.shared.camera import CameraModel
from hallnav.shared.mapfile import Map, load_map
from hallnav.sim.actors import Crowd
from hallnav.sim.body import BodyConfig, OdometryError, RobotBody, StepResult
from hallnav.sim.lighting import Lighting
from hallnav.sim.render import Frame, Renderer
from hallnav.sim.world import PoseInfo, World, WorldError

# How far a walker keeps from the robot's body: where it is, and where this step's command takes it.
# The walkers move first in a step, so one that only kept clear of where the robot was would let it
# close the gap by a step's travel (0.12 m at 0.8 m/s and 0.15 s) -- most of all one walking beside
# it or coming up from behind, out of the camera's view, whom only the walker can avoid.
WALKER_CLEARANCE_M = 0.1


class Simulation:
    """World + crowd + robot body + renderer, stepped together."""

    def __init__(self, map: Map | str | Path, seed: int = 0, pedestrians: int = 8,
                 lighting: Lighting | str | None = None, start: tuple[int, float] | None = None,
                 camera: CameraModel = CameraModel(), body: BodyConfig = BodyConfig(), furniture: int = 6,
                 world: World | None = None, odometry_error: OdometryError | None = None):
        m = map if isinstance(map, Map) else load_map(map)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if isinstance(pedestrians, bool) or not isinstance(pedestrians, (int, np.integer)) or pedestrians < 0:
            raise ValueError(f"pedestrians must be a non-negative integer, got {pedestrians!r}")
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC0DE]))
        self.world = world if world is not None else World.from_map(m, seed)
        if lighting == "random":
            lighting = Lighting.random(self.rng)
        elif lighting is not None and not isinstance(lighting, Lighting):
            raise ValueError(f"lighting must be a Lighting, 'random' or None, got {lighting!r}")
        self.lighting = lighting or Lighting()
        hid, frac = start if start is not None else (min(m.directed), 0.2)
        if hid not in m.directed:
            raise WorldError(f"start hallway {hid} is not in map {m.name!r} "
                             f"(hallways {min(m.directed)}..{max(m.directed)})")
        pose = self.world.pose_at(hid, frac)
        self.body = RobotBody(self.world, pose, body, odometry_error)
        self.crowd = Crowd(self.world, self.rng, n=0, furniture=furniture)
        self._keep_clear(pose)
        for _ in range(int(pedestrians)):
            ped = self.crowd.spawn_random(walking=bool(self.rng.random() > 0.3))
            if ped is not None and \
                    np.hypot(ped.xy[0] - pose[0], ped.xy[1] - pose[1]) < body.radius_m + ped.radius + 1.0:
                self.crowd.pedestrians.remove(ped)
        self.renderer = Renderer(self.world, camera, front_m=body.radius_m)
        self.time = 0.0
        self.frame_index = 0

    def _keep_clear(self, pose) -> None:
        """No furniture on top of, or right in front of, the start pose."""
        r = self.body.config.radius_m + 1.0
        self.crowd.static = [o for o in self.crowd.static
                             if np.hypot(o.xy[0] - pose[0], o.xy[1] - pose[1]) > r + o.radius]

    def step(self, v_cmd: float, w_cmd: float, dt: float) -> StepResult:
        """Advance crowd and body by ``dt`` seconds under the command (v m/s, w rad/s)."""
        x, y, th = self.body.pose
        heading = th + 0.5 * w_cmd * dt
        keep = self.body.config.radius_m + WALKER_CLEARANCE_M
        avoid = [((x, y), keep), ((x + v_cmd * dt * math.cos(heading), y + v_cmd * dt * math.sin(heading)), keep)]
        self.crowd.step(dt, avoid=avoid)
        result = self.body.step(v_cmd, w_cmd, dt, self.crowd.obstacles())
        self.time += dt
        return result

    def camera_frame(self, with_semantic: bool = True) -> Frame:
        """Render the camera at the current pose with the current actors and lighting."""
        frame_rng = np.random.default_rng(np.random.SeedSequence([self.world.seed, self.frame_index]))
        self.frame_index += 1
        return self.renderer.render(self.body.pose, self.crowd.obstacles(), self.lighting, frame_rng,
                                    with_semantic=with_semantic)

    def ground_truth(self) -> PoseInfo:
        return self.world.locate(self.body.pose, front_m=self.body.config.radius_m)


_WORLDS: dict = {}


def make_sim(cfg, map_: Map, start: tuple[int, float] | None = None, seed: int | None = None,
             pedestrians: int | None = None, furniture: int | None = None) -> Simulation:
    """The simulation behind an edge config's sim camera and sim body (``cfg``: an EdgeConfig).

    The building (``sim.world_seed``: its textures, what the network was
    trained to recognise) is built once per process and shared; ``seed``
    draws the crowd, the furniture and the lighting noise of one run.
    """
    if start is None and cfg.sim.start is not None:
        start = (int(cfg.sim.start[0]), float(cfg.sim.start[1]))
    key = (map_.hash, cfg.sim.world_seed)
    if key not in _WORLDS:
        _WORLDS[key] = World.from_map(map_, cfg.sim.world_seed)
    seed = cfg.sim.seed if seed is None else seed
    furniture = cfg.sim.furniture if furniture is None else furniture
    return Simulation(map_, seed=seed, start=start, camera=cfg.geometry.model(), world=_WORLDS[key],
                      pedestrians=cfg.sim.pedestrians if pedestrians is None else pedestrians, furniture=furniture,
                      odometry_error=odometry_error(cfg.sim.odometry_drift, seed))


def odometry_error(drift: float, seed: int) -> OdometryError | None:
    """``drift`` times a typical small base's odometry error, drawn from ``seed`` (None for 0: exact)."""
    if drift <= 0.0:
        return None
    typical = OdometryError()
    return OdometryError(typical.scale_sigma * drift, typical.slip_sigma * drift, typical.yaw_scale_sigma * drift,
                         typical.yaw_walk_deg * drift,
                         seed=int(np.random.SeedSequence([int(seed), 0x0D0]).generate_state(1)[0]))
