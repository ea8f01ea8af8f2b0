"""Assemble the edge's parts from its config: camera, perception source, drive.

The node and the closed-loop evaluation (hallnav.sim.evaluate) build the same
parts the same way, so what the evaluation measures is what ``hallnav edge``
runs. The ``sim`` camera and body read a simulation that hallnav.sim builds
and registers here: the edge never imports the simulator.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hallnav.edge import config as C
from hallnav.edge.camera import CameraSource, make_camera
from hallnav.edge.drive import CmdVelDrive, Drive, Ros2Drive, SimDrive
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
    fixes: Any = None  # hallnav.edge.fixes.Fixes, where positioning models are configured
    voice: Any = None  # hallnav.edge.guide.voice.EspeakVoice, where guide mode speaks


log = logging.getLogger(__name__)

# The simulator behind the ``sim`` camera and body: hallnav.sim registers it
# (register_sim), because the edge itself never imports the simulator.
_SIM_FACTORY: Callable[[C.EdgeConfig, Map], Any] | None = None


def register_sim(factory: Callable[[C.EdgeConfig, Map], Any]) -> None:
    """Name the function that builds a simulation for an edge config (hallnav.sim.harness.make_sim)."""
    global _SIM_FACTORY
    _SIM_FACTORY = factory


def make_source(cfg: C.EdgeConfig, map_: Map):
    """The perception source the config names; a model error is one CommandError line."""
    pc = cfg.perception
    if isinstance(pc, C.SimOraclePerceptionConfig):
        if not isinstance(cfg.camera, C.SimCameraConfig):
            raise CommandError("perception sim_oracle needs camera type sim (it reads the simulator's labels)", 2)
        return SimOraclePerception(map_)
    if isinstance(pc, C.NetworkPerceptionConfig):
        from hallnav.edge.inference import ModelError, choose_model

        try:
            path, why, slow = choose_model(pc.model, pc.precision)
            log.log(logging.WARNING if slow else logging.INFO, "perception: %s", why)
            return NetworkPerception(str(path), map_.hash, pc.threads)
        except ModelError as exc:
            raise CommandError(f"perception: {exc}", 2) from None
    raise CommandError(f"perception: no implementation for {type(pc).__name__}", 2)


def make_drive(cfg: C.EdgeConfig, sim=None, publish_cmd_vel: Callable[[bytes], None] | None = None,
               publish_ros2: Callable[[str, bytes], None] | None = None) -> Drive:
    """The drive ``cfg.drive`` names; the zenoh and ros2 drives publish through the node's callables."""
    if isinstance(cfg.drive, C.SimDriveConfig):
        return SimDrive(sim)
    if isinstance(cfg.drive, C.ZenohDriveConfig):
        if publish_cmd_vel is None:
            raise CommandError("drive zenoh: needs the node's Zenoh session (run 'hallnav edge')", 2)
        return CmdVelDrive(cfg.robot, publish_cmd_vel)
    if isinstance(cfg.drive, C.Ros2DriveConfig):
        if publish_ros2 is None:
            raise CommandError("drive ros2: needs the node's Zenoh session (run 'hallnav edge')", 2)
        return Ros2Drive(cfg.drive, publish_ros2)
    raise CommandError(f"drive: no implementation for {type(cfg.drive).__name__}", 2)


def make_parts(cfg: C.EdgeConfig, map_: Map, publish_cmd_vel: Callable[[bytes], None] | None = None,
               sim=None, source=None, publish_ros2: Callable[[str, bytes], None] | None = None) -> Parts:
    """Everything but the loop; ``sim``/``source`` may be passed in (tests, evaluation)."""
    needs_sim = isinstance(cfg.camera, C.SimCameraConfig) or isinstance(cfg.drive, C.SimDriveConfig)
    if needs_sim and sim is None:
        if _SIM_FACTORY is None:
            raise CommandError("camera or drive type sim: the simulator is not available in this process "
                               "(hallnav.sim registers it; run 'hallnav edge')", 2)
        sim = _SIM_FACTORY(cfg, map_)
    camera = make_camera(cfg.camera, sim=sim)
    if source is None:
        source = make_source(cfg, map_)
    drive = make_drive(cfg, sim, publish_cmd_vel, publish_ros2)
    return Parts(sim, camera, source, drive, getattr(source, "model_hash", "none"), make_fixes(cfg, map_),
                 make_voice(cfg))


def make_voice(cfg: C.EdgeConfig):
    """The guide's voice (None where guide mode is off or silent); a missing espeak-ng is one line."""
    g = cfg.guide
    if not g.enabled or g.voice == "none":
        return None
    from hallnav.edge.guide.voice import EspeakVoice, VoiceError

    try:
        return EspeakVoice(g.espeak_voice, g.words_per_min, g.wav_dir if g.voice == "wav" else None)
    except VoiceError as exc:
        raise CommandError(f"guide: {exc}", 2) from None


def make_fixes(cfg: C.EdgeConfig, map_: Map):
    """Paper B's positioning fixes the config names (None for none); the WiFi source's thread is started."""
    pc = cfg.positioning
    if not pc.scene_model and not pc.wifi_model:
        return None
    from hallnav.edge.fixes import Fixes
    from hallnav.edge.inference import ModelError
    from hallnav.edge.scene import ScenePositioner
    from hallnav.edge.wifi import WifiConfig, WifiPositioner, WifiSource

    try:
        scene = ScenePositioner.load(pc.scene_model, map_) if pc.scene_model else None
        wifi = WifiPositioner.load(pc.wifi_model, expect_map_hash=map_.hash) if pc.wifi_model else None
    except ModelError as exc:
        raise CommandError(f"positioning: {exc}", 2) from None
    rssi = None
    if wifi is not None:
        source = WifiSource(WifiConfig.from_dict(pc.wifi)).start()
        ids = wifi.ap_ids

        def rssi(now: float):   # the source's thread keeps the window filled
            return source.window(ids)[1]
    log.info("positioning fixes: %s", ", ".join(n for n, m in (("scene", scene), ("wifi", wifi)) if m))
    return Fixes(scene, wifi, rssi)
