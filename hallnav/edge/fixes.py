"""Positioning fixes for the route executor: paper B's scene blocks and WiFi positions, each at its own rate.

    fixes = Fixes(scene=ScenePositioner.load("models/scene.onnx", map_),
                  wifi=WifiPositioner.load("models/wifi.npz"), rssi=lambda now: source.window(ids)[1])
    loop = EdgeLoop(..., fix_source=fixes)

The loop calls ``fixes(rgb, now)`` once per frame; a scene fix is taken every
``scene_period_s`` (the classifier costs a few milliseconds, a block is
~1.1 m: twice a second is plenty at walking speed), a WiFi fix every
``wifi_period_s`` (a new scan arrives every ~2 s). ``rssi(now)`` gives the
current (access points, window) RSSI array in the positioner's order -- the
robot's ``WifiSource`` (``iw``), or the simulator's scanner. The last fix of
each kind is kept in ``last_scene`` / ``last_wifi`` with its time, for
telemetry and evaluation.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hallnav.edge.scene import ScenePositioner
from hallnav.edge.wifi import WifiPositioner

SceneTuple = tuple[int, float, float, float]  # hallway, along_m, sigma_m, confidence


class Fixes:
    """See the module docstring."""

    def __init__(self, scene: ScenePositioner | None = None, wifi: WifiPositioner | None = None,
                 rssi: Callable[[float], np.ndarray] | None = None, scene_period_s: float = 0.5,
                 wifi_period_s: float = 2.0) -> None:
        if (wifi is None) != (rssi is None):
            raise ValueError("a WiFi positioner needs an RSSI source and the other way round")
        self.scene, self.wifi, self.rssi = scene, wifi, rssi
        self.scene_period_s, self.wifi_period_s = scene_period_s, wifi_period_s
        self._scene_at = self._wifi_at = -np.inf
        self.last_scene: tuple[float, SceneTuple] | None = None
        self.last_wifi: tuple[float, tuple[float, float]] | None = None

    def fixes(self, rgb: np.ndarray, now: float) -> tuple[SceneTuple | None, tuple[float, float] | None]:
        scene = wifi = None
        if self.scene is not None and now - self._scene_at >= self.scene_period_s:
            self._scene_at = now
            f = self.scene.locate(rgb)
            scene = (f.hallway, f.along_m, f.sigma_m, f.confidence)
            self.last_scene = (now, scene)
        if self.wifi is not None and self.rssi is not None and now - self._wifi_at >= self.wifi_period_s:
            self._wifi_at = now
            wifi = self.wifi.locate(self.rssi(now))
            if wifi is not None:
                self.last_wifi = (now, wifi)
        return scene, wifi
