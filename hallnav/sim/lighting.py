"""Scene lighting for the renderer: sun, brightness, colour temperature, sensor noise, vignette.

``Lighting`` is what paper A's brightness/noise augmentation imitates, drawn per
frame (``Lighting.random``) or given; the sun position follows the time of day
unless set. ``colour_gains`` is the tint of light of a colour temperature as a
camera balanced for 6500 K sees it. The render pass (render.py) applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Lighting:
    """Scene lighting and sensor: what paper A's brightness/noise augmentation imitates."""

    time_of_day: float = 12.0  # hours, 5..21; sets the sun position unless given explicitly
    brightness: float = 1.0  # overall gain
    colour_temperature_k: float = 6500.0  # of the light; the camera's white balance is fixed at 6500 K
    noise_sigma: float = 2.0  # sensor noise, grey levels
    shadow: float = 0.6  # 0 = overcast (no shadows) .. 1 = hard sun
    vignette: float = 0.25  # wide-lens corner darkening
    sun_azimuth_deg: float | None = None  # compass, 0 = north (+y), 90 = east (+x)
    sun_elevation_deg: float | None = None

    def __post_init__(self) -> None:
        checks = (("time_of_day", 0.0, 24.0), ("brightness", 0.05, 4.0), ("colour_temperature_k", 1500.0, 15000.0),
                  ("noise_sigma", 0.0, 50.0), ("shadow", 0.0, 1.0), ("vignette", 0.0, 0.9))
        for name, lo, hi in checks:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ValueError(f"lighting {name} must be a number in {lo}..{hi}, got {v!r}")

    def sun(self) -> tuple[float, float]:
        """(azimuth, elevation) in degrees."""
        phase = (self.time_of_day - 6.0) / 12.0
        az = self.sun_azimuth_deg if self.sun_azimuth_deg is not None else 90.0 + 180.0 * phase
        el = self.sun_elevation_deg
        if el is None:
            el = max(5.0, 65.0 * math.sin(math.pi * min(max(phase, 0.0), 1.0)))
        return float(az) % 360.0, float(el)

    @classmethod
    def random(cls, rng: np.random.Generator) -> Lighting:
        """Daylight from early morning to dusk, overcast or sunny, clean or noisy."""
        t = float(rng.uniform(6.5, 19.5))
        low_sun = 1.0 - math.sin(math.pi * (t - 6.0) / 12.0)
        return cls(time_of_day=t,
                   brightness=float(np.clip(rng.normal(1.0 - 0.35 * low_sun, 0.15), 0.35, 1.6)),
                   colour_temperature_k=float(np.clip(rng.normal(6500 - 2500 * low_sun, 600), 2500, 9500)),
                   noise_sigma=float(rng.uniform(0.5, 7.0)),
                   shadow=float(rng.choice([0.0, rng.uniform(0.2, 1.0)], p=[0.25, 0.75])),
                   vignette=float(rng.uniform(0.1, 0.4)))

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _kelvin_rgb(k: float) -> np.ndarray:
    """Approximate RGB of a black body (Tanner Helland's fit), 0..1."""
    t = k / 100.0
    r = 1.0 if t <= 66 else min(1.0, 1.292936186 * (t - 60) ** -0.1332047592)
    g = (0.390081579 * math.log(t) - 0.631841444) if t <= 66 else 1.129890861 * (t - 60) ** -0.0755148492
    b = 1.0 if t >= 66 else (0.0 if t <= 19 else 0.543206789 * math.log(t - 10) - 1.196254089)
    return np.clip(np.array([r, g, b]), 0.05, 1.0)


def colour_gains(kelvin: float) -> np.ndarray:
    """Per-channel gain of light at ``kelvin`` seen by a camera balanced for 6500 K."""
    g = _kelvin_rgb(kelvin) / _kelvin_rgb(6500.0)
    return (g / g.mean() * 1.0).astype(np.float32)
