"""Simulated WiFi: RSSI of the map's access points along walks, and ``hallnav dataset wifi``.

Usage:
    hallnav dataset wifi --map deploy/maps/default.yaml --n 20000 --seed 1 --out data/wifi
    hallnav dataset wifi --n 2000 --seed 9001 --out data/wifi-test          # held out: new walks, same building
    hallnav dataset wifi --preset paper --n 4000 --seed 1 --out data/wifi-paper   # paper B's 256-scan windows

    from hallnav.sim.wifi import RssiField, RssiModel, Walls
    field = RssiField(RssiModel(), map_.access_points, Walls.from_world(world), seed=0)
    field.sample(xy, rng)      # (n, A) dBm as a driver reports it, NaN where not seen

The signal of access point a at point p, in dBm (``RssiModel``, all numbers configurable):

    tx_power(a) - ref_loss - 10 n log10(d / 1 m) - wall_loss * walls(a, p)
                - interior_loss * metres_inside(a, p) + shadow_a(p) + noise

* log-distance path loss: ``n`` = 3 (indoors, obstructed), 40 dB at 1 m (2.4 GHz
  free space: 20 log10(4 pi / lambda) = 40.05 dB), distances below 1 m clamped;
* walls from the world's geometry: the simulated building is the area that is
  neither walkway nor verge (``World.walkable | World.grass``); every crossing
  of its boundary on the straight AP-robot segment costs ``wall_loss_db`` (5 dB,
  a brick or concrete outer wall) and every metre inside it
  ``interior_loss_db_per_m`` (0.5 dB/m, the partitions and furniture inside
  that the world does not model). Outdoor walkways between buildings cost
  nothing beyond the path loss. Both are precomputed per access point on a
  0.5 m grid (where first needed) and interpolated, so a window costs microseconds;
* shadowing: a smooth Gaussian random field per access point (sigma 4 dB, its
  correlation falls to 1/e at 5 m; white noise on a 1 m grid, Gaussian-filtered),
  fixed by the *building's* seed -- the same for every walk, as a real
  building's is, which is what makes fingerprinting work at all;
* per-scan noise (fast fading, sigma 2 dB), independent per scan; then the
  value is rounded to 1 dBm as drivers report it, capped at -10 dBm, and a
  reading below -95 dBm (or a beacon missed, 2 %) is *not seen*: NaN.

Scan rate: a real ``iw dev wlan0 scan`` takes 1-3 s (it dwells on every
channel), so ``WifiScanner`` scans every 2 s by default (with +-0.2 s jitter).
Paper B's 1D-CNN reads windows of 256 samples: at a real scan rate that is
8.5 minutes, 512 m of walking, so the ``paper`` preset samples 10 times a
second (25.6 s per window), faster than any Linux scan can deliver; hallnav's
own default (``hallnav``) is 8 real scans, 16 s. ``--motion stop`` keeps the
robot still for the window, as paper B's robot stood when it collected.

A dataset window is one simulated walk at about 1 m/s (0.8-1.2) along the
hallways from a random point, a random turn at every intersection (back only
at a dead end), a smooth lateral offset within the walkway; its ground truth
(x, y, directed hallway, metres along it, paper B's block) is the robot's at
the window's last scan. The format is hallnav.edge.wifi's (``read_windows``).
Held-out windows: another ``--seed`` (walks and noise), the same
``--world-seed`` (building and shadowing).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hallnav.edge.wifi import RssiWindows, write_windows
from hallnav.shared.errors import CommandError
from hallnav.shared.mapfile import AccessPoint, Map

if TYPE_CHECKING:
    from hallnav.sim.world import World


@dataclass(frozen=True)
class RssiModel:
    """How a received signal strength comes about; the defaults are a typical 2.4 GHz indoor setting."""

    path_loss_exponent: float = 3.0  # 2 in free space; 2.7-3.5 in obstructed indoor space
    ref_loss_db: float = 40.0  # loss at 1 m, 2.4 GHz (free space 40.05 dB)
    wall_loss_db: float = 5.0  # per crossing of a building's wall
    interior_loss_db_per_m: float = 0.5  # per metre through a building (its unmodelled partitions)
    shadow_sigma_db: float = 4.0  # log-normal shadowing, standard deviation
    shadow_corr_m: float = 5.0  # distance at which the shadowing correlation falls to 1/e
    noise_sigma_db: float = 2.0  # per scan (fast fading, measurement)
    floor_dbm: float = -95.0  # weaker is not seen (NaN)
    max_dbm: float = -10.0  # drivers saturate
    miss_prob: float = 0.02  # a beacon missed in a scan although strong enough

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"RssiModel.{f.name}: expected a finite number, got {value!r}")
        nonneg = ("path_loss_exponent", "wall_loss_db", "interior_loss_db_per_m", "shadow_sigma_db",
                  "noise_sigma_db")
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ValueError(f"RssiModel.{name}: expected >= 0, got {getattr(self, name)}")
        if self.shadow_corr_m <= 0:
            raise ValueError(f"RssiModel.shadow_corr_m: expected metres > 0, got {self.shadow_corr_m}")
        if not 0.0 <= self.miss_prob < 1.0:
            raise ValueError(f"RssiModel.miss_prob: expected 0..1, got {self.miss_prob}")
        if self.floor_dbm >= self.max_dbm:
            raise ValueError(f"RssiModel.floor_dbm {self.floor_dbm} must be below max_dbm {self.max_dbm}")


class Walls:
    """Where the buildings are: a raster of open ground (walkway, verge) and the solid rest."""

    def __init__(self, open_mask: np.ndarray, origin, res_m: float):
        self.open = np.asarray(open_mask, bool)
        self.origin = np.asarray(origin, float).reshape(2)
        self.res = float(res_m)

    @classmethod
    def from_world(cls, world: World) -> Walls:
        """The simulated world's building: everything neither walkway nor verge (its walls' inside)."""
        from hallnav.sim.world import RES_M

        return cls((world.walkable | world.grass) > 0, world.origin, RES_M)

    @property
    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) corners in metres."""
        rows, cols = self.open.shape
        return self.origin.copy(), self.origin + np.array([cols - 1, rows - 1]) * self.res

    def solid(self, xy) -> np.ndarray:
        """True inside a building (or off the raster)."""
        cr = np.rint((np.asarray(xy, float) - self.origin) / self.res).astype(np.int64)
        rows, cols = self.open.shape
        inside = (cr[..., 0] >= 0) & (cr[..., 0] < cols) & (cr[..., 1] >= 0) & (cr[..., 1] < rows)
        c = np.clip(cr[..., 0], 0, cols - 1)
        r = np.clip(cr[..., 1], 0, rows - 1)
        return ~(inside & self.open[r, c])

    def crossings(self, a, xy, step_m: float = 0.1, min_run_m: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """(wall crossings, metres inside a building) on the segments from ``a`` to each of ``xy`` (n, 2).

        The segment is sampled every ``step_m`` at most and smoothed by a majority vote over ``min_run_m``,
        so a ray grazing a wall (running along the raster's staircase edge) counts the crossings it makes,
        not every stair.
        """
        a = np.asarray(a, float).reshape(2)
        xy = np.asarray(xy, float).reshape(-1, 2)
        dist = np.hypot(*(xy - a).T)
        walls = np.zeros(len(xy), np.int32)
        inside = np.zeros(len(xy))
        if len(xy) == 0:
            return walls, inside
        samples = int(np.ceil(dist.max() / step_m)) + 2
        t = np.linspace(0.0, 1.0, samples)
        k = max(1, int(round(min_run_m / step_m)) | 1)  # odd window
        chunk = max(1, 2_000_000 // samples)
        for lo in range(0, len(xy), chunk):
            p = a + t[None, :, None] * (xy[lo:lo + chunk, None, :] - a)
            solid = self.solid(p)
            if k > 1:  # majority over k samples, the ends padded with their own value
                padded = np.concatenate([np.repeat(solid[:, :1], k // 2, 1), solid,
                                         np.repeat(solid[:, -1:], k // 2, 1)], 1).astype(np.int32)
                cs = np.concatenate([np.zeros((len(p), 1), np.int32), np.cumsum(padded, 1)], 1)
                solid = (cs[:, k:] - cs[:, :-k]) * 2 > k
            walls[lo:lo + chunk] = np.count_nonzero(solid[:, 1:] != solid[:, :-1], axis=1)
            inside[lo:lo + chunk] = solid.mean(axis=1) * dist[lo:lo + chunk]
        return walls, inside


LOSS_GRID_M = 0.5
SHADOW_GRID_PER_CORR = 5  # shadow grid cells per correlation length


class _Grid:
    """Values on a regular grid (metres), looked up bilinearly (clamped at the edges)."""

    def __init__(self, values: np.ndarray, origin: np.ndarray, res: float):
        self.values = values  # (A, rows, cols)
        self.origin = origin
        self.res = res

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) → (n, A)."""
        cr = (np.asarray(xy, float).reshape(-1, 2) - self.origin) / self.res
        _, rows, cols = self.values.shape
        c = np.clip(cr[:, 0], 0, cols - 1.000001)
        r = np.clip(cr[:, 1], 0, rows - 1.000001)
        c0, r0 = np.floor(c).astype(int), np.floor(r).astype(int)
        fc, fr = c - c0, r - r0
        v = self.values
        out = ((v[:, r0, c0] * (1 - fc) + v[:, r0, c0 + 1] * fc) * (1 - fr)
               + (v[:, r0 + 1, c0] * (1 - fc) + v[:, r0 + 1, c0 + 1] * fc) * fr)
        return out.T


def _gaussian_field(rng: np.random.Generator, shape: tuple[int, int], sigma_cells: float) -> np.ndarray:
    """Unit-variance Gaussian random field: white noise convolved with a Gaussian of ``sigma_cells``.

    Its correlation at distance r is exp(-r^2 / (4 sigma^2)) (so 1/e at 2 sigma).
    """
    half = int(np.ceil(3 * sigma_cells))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_cells) ** 2)
    k /= np.sqrt(np.sum(k**2))  # separable: the 2-D kernel's squares sum to 1, so the variance is 1
    noise = rng.standard_normal((shape[0] + 2 * half, shape[1] + 2 * half))
    rows = np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 1, noise)
    return np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 0, rows)


class RssiField:
    """The mean signal of every access point over one building, and scans drawn from it."""

    def __init__(self, model: RssiModel, access_points, walls: Walls, seed: int = 0):
        self.model = model
        self.access_points: tuple[AccessPoint, ...] = tuple(access_points)
        if not self.access_points:
            raise ValueError("no access points: add access_points to the map (see hallnav/shared/mapfile.py)")
        self.walls = walls
        self.seed = int(seed)
        self.ap_xy = np.array([a.xy for a in self.access_points], float)
        self.tx = np.array([a.tx_power_dbm for a in self.access_points], float)
        lo, hi = walls.extent
        # Wall and interior losses on a grid: exact at its points (computed when first needed), bilinear between.
        self._loss_shape = tuple(int(v) for v in np.ceil((hi - lo) / LOSS_GRID_M).astype(int)[::-1] + 1)
        self._loss = _Grid(np.full((len(self.access_points), *self._loss_shape), np.nan, np.float32), lo, LOSS_GRID_M)
        self._any_solid = bool((~walls.open).any())
        # Shadowing: one seeded field per access point (seeded by its id, so adding one changes no other).
        res = model.shadow_corr_m / SHADOW_GRID_PER_CORR
        m = np.ceil((hi - lo) / res).astype(int) + 2
        shadow = np.empty((len(self.access_points), m[1], m[0]), np.float32)
        for i, a in enumerate(self.access_points):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x51F1, zlib.crc32(a.id.encode())]))
            shadow[i] = model.shadow_sigma_db * _gaussian_field(rng, (m[1], m[0]), SHADOW_GRID_PER_CORR / 2)
        self._shadow = _Grid(shadow, lo, res)

    @property
    def ap_ids(self) -> list[str]:
        return [a.id for a in self.access_points]

    def path_loss_db(self, xy) -> np.ndarray:
        """(n, A) log-distance path loss alone (no walls, no shadowing)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        d = np.maximum(np.hypot(xy[:, None, 0] - self.ap_xy[:, 0], xy[:, None, 1] - self.ap_xy[:, 1]), 1.0)
        return self.model.ref_loss_db + 10.0 * self.model.path_loss_exponent * np.log10(d)

    def wall_loss_db(self, xy) -> np.ndarray:
        """(n, A) loss through the buildings' walls and interiors."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if not self._any_solid:
            return np.zeros((len(xy), len(self.access_points)))
        self._fill_loss(xy)
        return self._loss(xy)

    def _fill_loss(self, xy: np.ndarray) -> None:
        """Compute the loss grid's points around ``xy`` that are not known yet."""
        rows, cols = self._loss_shape
        cr = (xy - self._loss.origin) / LOSS_GRID_M
        c0 = np.clip(np.floor(cr[:, 0]).astype(int), 0, cols - 2)
        r0 = np.clip(np.floor(cr[:, 1]).astype(int), 0, rows - 2)
        flat = np.unique(np.concatenate([(r0 + dr) * cols + c0 + dc for dr in (0, 1) for dc in (0, 1)]))
        values = self._loss.values.reshape(len(self.access_points), -1)
        todo = flat[np.isnan(values[0, flat])]
        if len(todo) == 0:
            return
        pts = self._loss.origin + np.stack([todo % cols, todo // cols], 1) * LOSS_GRID_M
        m = self.model
        for i, a in enumerate(self.ap_xy):
            crossed, inside = self.walls.crossings(a, pts)
            values[i, todo] = m.wall_loss_db * crossed + m.interior_loss_db_per_m * inside

    def shadow_db(self, xy) -> np.ndarray:
        """(n, A) the building's shadowing at these points."""
        return self._shadow(xy)

    def mean_dbm(self, xy) -> np.ndarray:
        """(n, A) the expected signal, before per-scan noise and the driver's rounding."""
        return self.tx - self.path_loss_db(xy) - self.wall_loss_db(xy) + self.shadow_db(xy)

    def sample(self, xy, rng: np.random.Generator) -> np.ndarray:
        """(n, A) one scan per point as a driver reports it: whole dBm, NaN where not seen."""
        m = self.model
        mean = self.mean_dbm(xy)
        value = np.minimum(np.rint(mean + rng.normal(0.0, m.noise_sigma_db, mean.shape)), m.max_dbm)
        seen = (value >= m.floor_dbm) & (rng.random(mean.shape) >= m.miss_prob)
        return np.where(seen, value, np.nan).astype(np.float32)


@dataclass(frozen=True)
class ScanConfig:
    """When scans happen and how many make a window."""

    period_s: float = 2.0  # one `iw dev wlan0 scan` every 2 s: a real scan takes 1-3 s
    jitter_s: float = 0.2  # scans do not take equally long
    window: int = 8  # scans per window: 16 s at the real rate

    def __post_init__(self) -> None:
        if not (isinstance(self.period_s, (int, float)) and math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"scan period must be seconds > 0, got {self.period_s!r}")
        if not (isinstance(self.jitter_s, (int, float)) and 0 <= self.jitter_s < self.period_s / 2):
            raise ValueError(f"scan jitter must be 0 .. period/2 s, got {self.jitter_s!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or not 1 <= self.window <= 4096:
            raise ValueError(f"window must be 1..4096 scans, got {self.window!r}")


# hallnav's own setting, and paper B's 256-sample window at a rate no Linux scan reaches (25.6 s, not 8.5 min).
PRESETS = {"hallnav": ScanConfig(), "paper": ScanConfig(period_s=0.1, jitter_s=0.01, window=256)}


class WifiScanner:
    """Scans at a real rate: ``window`` scans ``period_s`` apart (jittered), read from an ``RssiField``."""

    def __init__(self, field: RssiField, config: ScanConfig = ScanConfig()):
        self.field = field
        self.config = config

    def scan_times(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """Times (s, from 0) of ``count`` (default: a window's) consecutive scans."""
        c = self.config
        k = np.arange(c.window if count is None else count, dtype=float)
        t = k * c.period_s + rng.uniform(-c.jitter_s, c.jitter_s, k.shape)  # jitter < period/2: still in order
        return t - t[0]

    def scan(self, xy, rng: np.random.Generator) -> np.ndarray:
        """(n, A) the scans taken at points ``xy`` (n, 2)."""
        return self.field.sample(xy, rng)


# --- walks -----------------------------------------------------------------------------------

SPEED_RANGE = (0.8, 1.2)  # m/s, a walking robot
END_TAPER_M = 2.0  # the lateral offset returns to the centreline near intersections


def _legs(m: Map, rng: np.random.Generator, hid: int, s0: float, distance: float) -> list[tuple[int, float, float]]:
    """Legs (directed hallway, start s on it, walked distance at its start) covering ``distance`` from (hid, s0)."""
    legs = [(hid, s0, 0.0)]
    walked = m.directed[hid].length - s0
    while walked < distance:
        options = [n for n, turn in m.successors(hid) if turn != "back"] or [n for n, _ in m.successors(hid)]
        hid = int(options[rng.integers(len(options))])
        legs.append((hid, 0.0, walked))
        walked += m.directed[hid].length
    return legs


def walk(m: Map, rng: np.random.Generator, times: np.ndarray, moving: bool = True):
    """One random walk sampled at ``times`` (s): (xy (n, 2), directed hallway, s along it) at each time."""
    ids = sorted(m.directed)
    lengths = np.array([m.directed[i].length for i in ids])
    hid = int(ids[rng.choice(len(ids), p=lengths / lengths.sum())])
    s0 = float(rng.uniform(0.0, m.directed[hid].length))
    speed = float(rng.uniform(*SPEED_RANGE)) if moving else 0.0
    dist = speed * (np.asarray(times, float) - times[0])
    legs = _legs(m, rng, hid, s0, float(dist[-1]))
    starts = np.array([leg[2] for leg in legs])
    which = np.clip(np.searchsorted(starts, dist, side="right") - 1, 0, len(legs) - 1)
    xy = np.empty((len(dist), 2))
    hall = np.empty(len(dist), np.int16)
    along = np.empty(len(dist))
    for k in np.unique(which):
        leg_id, leg_s0, leg_start = legs[k]
        d = m.directed[leg_id]
        sel = which == k
        s = np.clip(leg_s0 + dist[sel] - leg_start, 0.0, d.length)
        cum, poly = d.cumulative, d.polyline
        seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(cum) - 2)
        direction = poly[seg + 1] - poly[seg]
        normal = np.stack([-direction[:, 1], direction[:, 0]], 1) / np.maximum(
            np.hypot(direction[:, 0], direction[:, 1]), 1e-12)[:, None]
        amplitude = float(rng.uniform(-1.0, 1.0)) * max(0.0, d.width / 2 - 0.5)
        taper = np.clip(np.minimum(s, d.length - s) / END_TAPER_M, 0.0, 1.0)
        centre = np.stack([np.interp(s, cum, poly[:, 0]), np.interp(s, cum, poly[:, 1])], 1)
        xy[sel] = centre + (amplitude * taper)[:, None] * normal
        hall[sel], along[sel] = leg_id, s
    return xy, hall, along


def make_windows(m: Map, field: RssiField, n: int, seed: int, scan: ScanConfig = ScanConfig(),
                 moving: bool = True) -> RssiWindows:
    """``n`` windows, each from its own walk; the same (field, seed) gives the same windows."""
    if n < 1:
        raise ValueError(f"number of windows must be >= 1, got {n}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xA11C]))
    scanner = WifiScanner(field, scan)
    a, w = len(field.access_points), scan.window
    rssi = np.empty((n, a, w), np.float32)
    t_s = np.empty((n, w), np.float32)
    xy_end = np.empty((n, 2), np.float32)
    hall_end = np.empty(n, np.int16)
    along_end = np.empty(n, np.float32)
    block = np.empty(n, np.int32)
    for i in range(n):
        times = scanner.scan_times(rng)
        xy, hall, along = walk(m, rng, times, moving)
        rssi[i] = scanner.scan(xy, rng).T
        t_s[i] = times - times[-1]
        xy_end[i], hall_end[i], along_end[i] = xy[-1], hall[-1], along[-1]
        block[i] = m.block_at(int(hall[-1]), float(along[-1]))
    manifest = {
        "map": m.name, "map_hash": m.hash, "seed": int(seed), "world_seed": field.seed,
        "access_points": [{"id": ap.id, "xy": list(ap.xy), "tx_power_dbm": ap.tx_power_dbm}
                          for ap in field.access_points],
        "window": w, "period_s": scan.period_s, "jitter_s": scan.jitter_s, "motion": "walk" if moving else "stop",
        "rssi_model": dataclasses.asdict(field.model),
        "not_seen_share": round(float(np.isnan(rssi).mean()), 4),
    }
    return RssiWindows(rssi, t_s, xy_end, hall_end, along_end, block, manifest)


def field_for_map(m: Map, world_seed: int = 0, model: RssiModel = RssiModel()) -> RssiField:
    """The building of map ``m`` (world seed ``world_seed``) with the map's access points."""
    from hallnav.sim.world import World

    if not m.access_points:
        raise ValueError(f"map {m.name!r} has no access_points: add them to the map file "
                         "(access_points: [{id, xy, tx_power_dbm}])")
    return RssiField(model, m.access_points, Walls.from_world(World.from_map(m, world_seed)), world_seed)


class SimRssi:
    """The robot's own scans in a running simulation: one every ``period_s`` at the body's true position.

    ``rssi(now)`` (hallnav.edge.fixes) returns the last ``window`` scans, oldest first, as (access points,
    window) dBm in ``ap_ids``' order, NaN where not seen or not scanned yet -- what ``WifiSource.window``
    gives on a robot.
    """

    def __init__(self, field: RssiField, body, ap_ids: list[str], window: int, period_s: float = 2.0,
                 seed: int = 0) -> None:
        order = {a: i for i, a in enumerate(field.ap_ids)}
        self.columns = [order.get(a) for a in ap_ids]
        self.field, self.body, self.period_s = field, body, period_s
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CA7]))
        self.rows = np.full((len(ap_ids), window), np.nan, np.float32)
        self._next: float | None = None

    def __call__(self, now: float) -> np.ndarray:
        if self._next is None:
            self._next = now
        while now >= self._next:
            scan = self.field.sample(np.array([self.body.pose[:2]], float), self.rng)[0]
            row = np.array([np.nan if c is None else scan[c] for c in self.columns], np.float32)
            self.rows = np.concatenate([self.rows[:, 1:], row[:, None]], axis=1)
            self._next += self.period_s
        return self.rows


# --- hallnav dataset wifi --------------------------------------------------------------------


def register(groups: dict) -> None:
    """Add ``wifi`` to ``hallnav dataset`` (cheap: nothing heavy is imported)."""
    p = groups["dataset"].add_parser("wifi", help="RSSI windows of the map's access points along simulated walks",
                                     description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", type=Path, default=None, help="map file with access_points (default: the default map)")
    p.add_argument("--n", type=int, required=True, help="number of windows")
    p.add_argument("--seed", type=int, default=0, help="seed of the walks and the per-scan noise (default 0)")
    p.add_argument("--world-seed", type=int, default=0, help="seed of the building and its shadowing (default 0)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (windows.npz + manifest.json)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="hallnav",
                   help="hallnav: 8 scans 2 s apart (real iw rate); paper: 256 scans 0.1 s apart (default hallnav)")
    p.add_argument("--window", type=int, help="scans per window (overrides the preset)")
    p.add_argument("--period", type=float, help="seconds between scans (overrides the preset)")
    p.add_argument("--motion", choices=("walk", "stop"), default="walk",
                   help="walk at about 1 m/s, or stand still for the window (paper B's collection)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=cmd_dataset_wifi)


def cmd_dataset_wifi(args: argparse.Namespace) -> int:
    import time

    from hallnav.shared.mapfile import MapError, default_map_path, load_map
    from hallnav.sim.world import WorldError

    if args.n < 1:
        raise CommandError(f"--n must be >= 1, got {args.n}", 2)
    if args.out.exists() and not args.overwrite:
        raise CommandError(f"{args.out}: already exists (remove it or pass --overwrite)")
    preset = PRESETS[args.preset]
    try:
        scan = dataclasses.replace(preset, **{k: v for k, v in (("window", args.window), ("period_s", args.period))
                                              if v is not None})
        if args.period is not None:
            scan = dataclasses.replace(scan, jitter_s=min(scan.jitter_s, args.period / 10))
        m = load_map(args.map if args.map is not None else default_map_path())
        t0 = time.perf_counter()
        field = field_for_map(m, args.world_seed)
        windows = make_windows(m, field, args.n, args.seed, scan, moving=args.motion == "walk")
    except (MapError, WorldError, ValueError) as exc:
        raise CommandError(str(exc), 2) from None
    partial = args.out.with_name(args.out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    write_windows(partial, windows)
    if args.out.exists():
        shutil.rmtree(args.out)
    partial.rename(args.out)
    print(f"wrote {args.n} windows of {scan.window} scans {scan.period_s:g} s apart ({args.motion}), "
          f"{len(field.access_points)} access points, {windows.manifest['not_seen_share']:.1%} not seen, "
          f"to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0
