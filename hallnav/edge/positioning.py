"""Where along its hallway the robot is: odometry, intersections, scene blocks and WiFi in one estimate.

Pure: no I/O, no clock of its own (times are passed in).

Paper A's network says which directed hallway the robot is in, never where in
it; wheel odometry says how far it drove, with an error that grows (a wheel
scale error of about 1 % and slip, ``hallnav.sim.body.OdometryError``). Paper
B positions from the camera (a scene classifier names the ~1.1 m block,
``hallnav.edge.scene``) and from WiFi (a 1D-CNN on the access points' RSSI),
and corrects WiFi with the scene fix every 60 s.

``AlongFilter`` is hallnav's fusion: a Kalman filter over (s, b) -- s the
metres from the start of the current directed hallway, b the odometry's
relative scale error (it reads 1 + b times the distance) -- that predicts with
every odometry increment (s += ds (1 - b); variance grows with slip and with
b's uncertainty) and
corrects with every fix that passes a 3-sigma gate:

* ``intersection``: the end marker of the hallway reached (paper A's
  detection), s = the marker's arclength, sigma 0.5 m (the detection fires
  a few frames after the marker);
* ``scene``: a block's centre, sigma = block length / sqrt(12), weighted by
  the classifier's confidence;
* ``wifi``: the WiFi position projected on the hallway (rejected when it lies
  off the hallway by more than its width), sigma from the model's test error.

The scale error b persists across hallways (it is the base's, not the
hallway's): after a few corrections odometry itself is calibrated, which is
what makes the fusion better than correcting now and then. A fix that fails
the gate is counted (``rejected``) and ignored: one bad classification never
moves the estimate far.

``PaperB`` is paper B's scheme as written, the baseline: WiFi positioning
while moving, offset by the scene fix every ``period_s`` (60 s).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from hallnav.edge.config import PositioningConfig
from hallnav.shared.mapfile import Map

SOURCES = ("intersection", "scene", "wifi")


@dataclass(frozen=True)
class AlongPose:
    """The estimate: where along which hallway, how sure, and on the map."""

    hallway: int
    along_m: float
    sigma_m: float
    xy: tuple[float, float]
    heading: float  # the hallway's direction of travel there (radians, CCW from +x)
    scale: float  # the odometry's estimated relative scale error (it reads 1 + scale times the distance)


@dataclass
class AlongFilter:
    """Kalman filter over (s, scale error) along the current directed hallway; see the module docstring."""

    map: Map
    cfg: PositioningConfig = field(default_factory=PositioningConfig)
    hallway: int | None = None
    x: np.ndarray = field(default_factory=lambda: np.zeros(2))
    P: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    used: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.P = np.diag([0.0, self.cfg.scale_sigma ** 2])

    def enter(self, hallway: int, along_m: float, sigma_m: float = 0.3) -> None:
        """The robot is now in ``hallway`` at ``along_m`` (a turn into it, or a start); the scale is kept."""
        if hallway not in self.map.directed:
            raise ValueError(f"hallway {hallway} is not in map {self.map.name!r}")
        self.hallway = hallway
        self.x = np.array([along_m, self.x[1]])
        P = np.zeros((2, 2))
        P[0, 0] = sigma_m ** 2
        P[1, 1] = self.P[1, 1]
        self.P = P

    def predict(self, ds: float) -> None:
        """Odometry says the robot moved ``ds`` metres along (negative: backwards)."""
        if self.hallway is None or ds == 0.0:
            return
        F = np.array([[1.0, -ds], [0.0, 1.0]])
        self.x = np.array([self.x[0] + ds * (1.0 - self.x[1]), self.x[1]])
        Q = np.diag([self.cfg.slip_sigma ** 2 * abs(ds), self.cfg.scale_walk ** 2 * abs(ds)])
        self.P = F @ self.P @ F.T + Q

    def correct(self, source: str, along_m: float, sigma_m: float) -> bool:
        """A fix from ``source``; False (and counted in ``rejected``) where it fails the gate."""
        if self.hallway is None:
            return False
        H = np.array([1.0, 0.0])
        S = float(H @ self.P @ H) + sigma_m ** 2
        innovation = along_m - float(self.x[0])
        if innovation ** 2 > self.cfg.gate_sigma ** 2 * S:
            self.rejected[source] += 1
            return False
        K = self.P @ H / S
        self.x = self.x + K * innovation
        self.P = (np.eye(2) - np.outer(K, H)) @ self.P
        self.used[source] += 1
        return True

    def at_marker(self) -> bool:
        """The end marker of the hallway was detected: a fix at its arclength."""
        if self.hallway is None:
            return False
        return self.correct("intersection", marker_along(self.map, self.hallway), self.cfg.intersection_sigma_m)

    def scene(self, hallway: int, along_m: float, sigma_m: float, confidence: float) -> bool:
        """A scene-block fix; only one of the current hallway, and confident enough, is used."""
        if hallway != self.hallway or confidence < self.cfg.min_scene_confidence:
            self.rejected["scene"] += hallway != self.hallway
            return False
        return self.correct("scene", along_m, sigma_m / max(confidence, 1e-3))

    def wifi(self, xy: tuple[float, float]) -> bool:
        """A WiFi position on the map, projected on the current hallway."""
        if self.hallway is None:
            return False
        d = self.map.directed[self.hallway]
        s, lateral = d.project(np.asarray(xy, float))
        if abs(lateral) > d.width + self.cfg.wifi_sigma_m:
            self.rejected["wifi"] += 1
            return False
        return self.correct("wifi", s, self.cfg.wifi_sigma_m)

    def pose(self) -> AlongPose | None:
        if self.hallway is None:
            return None
        d = self.map.directed[self.hallway]
        s = float(min(max(self.x[0], 0.0), d.length))
        x, y = d.point_at(s)
        return AlongPose(self.hallway, s, math.sqrt(max(self.P[0, 0], 0.0)), (float(x), float(y)),
                         d.heading_at(s), float(self.x[1]))


def marker_along(m: Map, hallway: int) -> float:
    """Arclength of the end marker of a directed hallway: the edge of its end intersection's square."""
    d = m.directed[hallway]
    return max(0.0, d.length - m.intersection_radius(d.end))


@dataclass
class PaperB:
    """Paper B's positioning: WiFi while moving, offset by the scene fix every ``period_s`` seconds."""

    map: Map
    period_s: float = 60.0
    hallway: int | None = None
    offset: float = 0.0
    wifi_along: float | None = None
    last_correction: float | None = None

    def enter(self, hallway: int) -> None:
        self.hallway, self.wifi_along, self.offset = hallway, None, 0.0

    def wifi(self, xy: tuple[float, float]) -> None:
        if self.hallway is not None:
            self.wifi_along = self.map.directed[self.hallway].project(np.asarray(xy, float))[0]

    def scene(self, t: float, hallway: int, along_m: float) -> None:
        """A scene fix at time ``t``: taken as the correction once every ``period_s``."""
        due = self.last_correction is None or t - self.last_correction >= self.period_s
        if due and hallway == self.hallway and self.wifi_along is not None:
            self.offset = along_m - self.wifi_along
            self.last_correction = t

    def along(self) -> float | None:
        return None if self.wifi_along is None else self.wifi_along + self.offset
