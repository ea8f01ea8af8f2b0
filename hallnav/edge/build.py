"""Assemble the edge's parts from its config: sim, camera, perception source, drive.

The node and the closed-loop evaluation build the same parts the same way,
so what the evaluation measures is what ``hallnav edge`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from hallnav.edge import config as C
from hallnav.edge.camera import CameraSource, make_camera
from hallnav.edge.drive import CmdVelDrive, Drive, SimDrive
from hallnav.edge.perception import NetworkPerception, SimOraclePerception
from hallnav.shared.errors import CommandError
from hallnav.shared.mapfile import Map


@dataclass
class Parts:
    sim: Any
    camera: CameraSource
    source: Any
    drive: Drive
    model_hash: str


_WORLDS: dict = {}


def make_sim(cfg: C.EdgeConfig, map_: Map, start: tuple[int, float] | None = None, seed: int | None = None,
             pedestrians: int | None = None, furniture: int | None = None):
    """The simulation behind the sim camera and sim body.

    The building (``sim.world_seed``: its textures, what the network was
    trained to recognise) is built once per process and shared; ``seed``
    draws the crowd, the furniture and the lighting noise of one run.
    """
    from hallnav.sim.simulation import Simulation
    from hallnav.sim.world import World

    if start is None and cfg.sim.start is not None:
        start = (int(cfg.sim.start[0]), float(cfg.sim.start[1]))
    key = (map_.hash, cfg.sim.world_seed)
    if key not in _WORLDS:
        _WORLDS[key] = World.from_map(map_, cfg.sim.world_seed)
    seed = cfg.sim.seed if seed is None else seed
    furniture = cfg.sim.furniture if furniture is None else furniture
    return Simulation(map_, seed=seed, start=start, camera=cfg.geometry.model(), world=_WORLDS[key],
                      pedestrians=cfg.sim.pedestrians if pedestrians is None else pedestrians, furniture=furniture)


def make_source(cfg: C.EdgeConfig, map_: Map):
    """The perception source the config names; a model error is one CommandError line."""
    pc = cfg.perception
    if isinstance(pc, C.SimOraclePerceptionConfig):
        if not isinstance(cfg.camera, C.SimCameraConfig):
            raise CommandError("perception sim_oracle needs camera type sim (it reads the simulator's labels)", 2)
        return SimOraclePerception(map_)
    if isinstance(pc, C.NetworkPerceptionConfig):
        from hallnav.edge.inference import ModelError

        try:
            return NetworkPerception(pc.model, pc.backend, map_.hash, pc.threads)
        except ModelError as exc:
            raise CommandError(f"perception: {exc}", 2) from None
    raise CommandError(f"perception: no implementation for {type(pc).__name__}", 2)


def make_parts(cfg: C.EdgeConfig, map_: Map, publish_cmd_vel: Callable[[bytes], None] | None = None,
               sim=None, source=None) -> Parts:
    """Everything but the loop; ``sim``/``source`` may be passed in (tests, evaluation)."""
    needs_sim = isinstance(cfg.camera, C.SimCameraConfig) or isinstance(cfg.drive, C.SimDriveConfig)
    if needs_sim and sim is None:
        sim = make_sim(cfg, map_)
    camera = make_camera(cfg.camera, sim=sim)
    if source is None:
        source = make_source(cfg, map_)
    if isinstance(cfg.drive, C.SimDriveConfig):
        drive: Drive = SimDrive(sim)
    elif isinstance(cfg.drive, C.ZenohDriveConfig):
        if publish_cmd_vel is None:
            raise CommandError("drive zenoh: needs the node's Zenoh session (run 'hallnav edge')", 2)
        drive = CmdVelDrive(cfg.robot, publish_cmd_vel)
    else:
        raise CommandError(f"drive: no implementation for {type(cfg.drive).__name__}", 2)
    return Parts(sim, camera, source, drive, getattr(source, "model_hash", "none"))
