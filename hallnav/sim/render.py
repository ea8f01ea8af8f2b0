"""A 2.5-D renderer: vertical walls, flat floor, flat soffits, cylinder actors; labels by construction.

Why 2.5-D: the world is vertical walls on a flat floor, so each pixel's ray is
fully described by its horizontal bearing and its slope. Once per camera we
precompute, per pixel, the bearing bin (1280 bins uniform in tan(bearing)), the
slope dz/dxy, the floor point the ray meets (robot frame) and the soffit point.
Per frame: cast the 1280 bin rays against all wall segments (numpy,
vectorised), look walls up in the texture atlas, floor and soffits up in the
world rasters with ``cv2.remap``, paint actors with a depth test, then light.
A semantic buffer of the same pass gives the labels, so pedestrians, tables
and grass cut the driveable boundary exactly where they are drawn.

Labels (paper A §3, ``Labels``):

* ``hallway``: directed hallway ID from ``World.locate`` (None in an
  intersection square, off the walkways, or facing > 80 degrees off the hallway).
* ``driveable``: 64 floats, one per 10-px column slice: the number of rows,
  counted up from the bottom, that are driveable floor before the first pixel
  that is not, divided by the image height. A slice takes the *lowest* of its
  10 columns, so an obstacle covering any column of a slice cuts it.
* ``intersection``: 1 from the marker line onward (robot front), 0 at 40 cm
  before it and earlier, None in between (``World.locate``).
* ``goal``: the image point (u/width, v/height) of the far end of the hallway
  at floor level: the centreline point where the hallway reaches its end
  intersection, or, on a curved hallway whose end is hidden, the farthest
  centreline point still in line of sight. Obstacles do not move it (paper A
  §3.4). None when there is no hallway or the point is behind/outside the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hallnav.shared.camera import CameraModel
from hallnav.sim import textures as tx
from hallnav.sim.world import (CEIL_RES_M, CEILING_H_M, RES_M, SEM_FLOOR, SEM_OBJECT, SEM_PERSON, SEM_SKY,
                               SEM_WALL, PoseInfo, World)

N_SLICES = 64
N_BINS = 1280
MAX_RANGE_M = 80.0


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
    def random(cls, rng: np.random.Generator) -> "Lighting":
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


@dataclass
class Labels:
    hallway: int | None
    driveable: np.ndarray | None  # (64,) float32 fractions of image height
    intersection: int | None
    goal: tuple[float, float] | None  # (u, v) normalised to [0, 1]


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    semantic: np.ndarray | None  # (H, W) uint8, world.SEM_*
    labels: Labels
    pose: tuple[float, float, float]
    truth: PoseInfo | None = None
    depth: np.ndarray | None = field(default=None, repr=False)  # (H, W) float32 horizontal metres; inf = sky


class Renderer:
    """Renders frames of one world through one camera; see the module docstring."""

    def __init__(self, world: World, camera: CameraModel = CameraModel(), front_m: float = 0.3):
        if not isinstance(world, World):
            raise TypeError(f"Renderer needs a World, got {type(world).__name__}")
        if not isinstance(camera, CameraModel):
            raise TypeError(f"Renderer needs a CameraModel, got {type(camera).__name__}")
        self.world = world
        self.camera = camera
        self.front_m = float(front_m)
        self._precompute()
        self._sky_cache: dict = {}

    # -- per-camera tables -------------------------------------------------------

    def _precompute(self) -> None:
        cam = self.camera
        H, W = cam.height, cam.width
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        d = cam.pixel_rays(u, v)
        dxy = np.hypot(d[..., 0], d[..., 1])
        self.slope = (d[..., 2] / dxy).astype(np.float32)  # dz per metre of horizontal travel
        ux, uy = d[..., 0] / dxy, d[..., 1] / dxy
        self.ux, self.uy = ux.astype(np.float32), uy.astype(np.float32)
        tan_b = uy / ux
        self.tan_lo, self.tan_hi = float(tan_b.min()), float(tan_b.max())
        idx = np.rint((tan_b - self.tan_lo) / (self.tan_hi - self.tan_lo) * (N_BINS - 1)).astype(np.int32)
        self.bin_of = idx
        tb = np.linspace(self.tan_lo, self.tan_hi, N_BINS)
        self.bin_dir = np.stack([1.0 / np.sqrt(1 + tb**2), tb / np.sqrt(1 + tb**2)], -1)  # robot frame, unit
        h = cam.mount_height_m
        self.h = h
        floor = d[..., 2] < -1e-9
        self.floor_row0 = int(np.argmax(floor.any(axis=1)))  # rows >= this may see floor
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(floor, h / -d[..., 2], np.nan)
            df = np.where(floor, t * dxy, np.inf)
        self.floor_dist = df.astype(np.float32)
        self.floor_gx = (cam.forward_offset_m + t * d[..., 0]).astype(np.float32)
        self.floor_gy = (t * d[..., 1]).astype(np.float32)
        up = d[..., 2] > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where(up, (CEILING_H_M - h) / d[..., 2], np.nan)
            dc = np.where(up, tc * dxy, np.inf)
        self.ceil_dist = dc.astype(np.float32)
        self.ceil_gx = (cam.forward_offset_m + tc * d[..., 0]).astype(np.float32)
        self.ceil_gy = (tc * d[..., 1]).astype(np.float32)
        self.ceil_rows = int(H - np.argmax(up[::-1].any(axis=1)))  # rows < this may see the soffit
        yy, xx = (v - (H - 1) / 2) / (H / 2), (u - (W - 1) / 2) / (W / 2)
        self.radial2 = ((xx**2 + yy**2) / 2).astype(np.float32)
        self.elev = np.degrees(np.arctan(self.slope)).astype(np.float32)
        bank_rng = np.random.default_rng(12345)
        self._noise_bank = np.clip(bank_rng.normal(0, 32, (H + 64, W + 64, 3)), -127, 127).astype(np.int8)
        w = self.world
        self._seg_len = w.walls.length.astype(np.float32)

    # -- ray casting -------------------------------------------------------------

    @staticmethod
    def _cast(origin: np.ndarray, dirs: np.ndarray, p0: np.ndarray, p1: np.ndarray):
        """Nearest hit of each ray (origin + t dir) on segments p0-p1: (t, segment index, fraction along)."""
        n = len(dirs)
        if len(p0) == 0:
            return np.full(n, np.inf, np.float32), np.zeros(n, np.int32), np.zeros(n, np.float32)
        e = (p1 - p0).astype(np.float32)
        wv = (p0 - origin).astype(np.float32)
        # Cull segments that lie entirely behind the camera or out of range.
        fwd = dirs.mean(axis=0)
        keep = np.flatnonzero(((wv @ fwd > -0.5) | ((wv + e) @ fwd > -0.5))
                              & (np.minimum(np.hypot(*wv.T), np.hypot(*(wv + e).T)) < MAX_RANGE_M))
        if len(keep) == 0:
            return np.full(n, np.inf, np.float32), np.zeros(n, np.int32), np.zeros(n, np.float32)
        e, wv = e[keep], wv[keep]
        dx, dy = dirs[:, 0:1].astype(np.float32), dirs[:, 1:2].astype(np.float32)
        den = dx * e[:, 1] - dy * e[:, 0]
        cross_we = wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / den
            t = cross_we * inv
            a = (wv[:, 0] * dy - wv[:, 1] * dx) * inv
        bad = (t <= 1e-4) | (a < 0.0) | (a > 1.0) | ~np.isfinite(t)
        t[bad] = np.inf
        j = np.argmin(t, axis=1)
        rows = np.arange(n)
        return t[rows, j], keep[j].astype(np.int32), a[rows, j]

    # -- main entry --------------------------------------------------------------

    def render(self, pose, obstacles=(), lighting: Lighting | None = None, rng: np.random.Generator | None = None,
               with_semantic: bool = True, with_depth: bool = False) -> Frame:
        """Render and label the frame seen from ``pose`` (x, y, theta: world metres, rad CCW from +x)."""
        import cv2

        try:
            x, y, th = (float(v) for v in pose)
        except (TypeError, ValueError):
            raise ValueError(f"pose must be (x, y, theta) numbers, got {pose!r}") from None
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise ValueError(f"pose must be finite, got {pose!r}")
        lighting = lighting if lighting is not None else Lighting()
        if not isinstance(lighting, Lighting):
            raise TypeError(f"lighting must be a Lighting, got {type(lighting).__name__}")
        if rng is None:  # deterministic per pose: same pose, same bytes
            rng = np.random.default_rng(abs(hash((round(x, 6), round(y, 6), round(th, 6)))) % (2**32))
        cam = self.camera
        H, W = cam.height, cam.width
        w = self.world
        c, s = math.cos(th), math.sin(th)
        cam_xy = np.array([x + c * cam.forward_offset_m, y + s * cam.forward_offset_m])
        rot = np.array([[c, -s], [s, c]])
        dirs = self.bin_dir @ rot.T

        # Walls.
        tw, sid, frac = self._cast(cam_xy, dirs, w.walls.p0, w.walls.p1)
        along_m = frac * self._seg_len[sid]
        col_bin = (w.walls.atlas_x[sid] + along_m / tx.TEXEL_M).astype(np.float32)
        row_bin = (w.walls.atlas_y[sid] + tx.WALL_TEX_H_M / tx.TEXEL_M).astype(np.float32)
        hgt_bin = w.walls.height[sid].astype(np.float32)
        tw = np.minimum(tw, np.float32(1e4))
        b = self.bin_of
        D = tw[b]
        z = self.h + self.slope * D
        floor = self.floor_dist < D
        wall = ~floor & (z <= hgt_bin[b])
        depth = np.where(floor, self.floor_dist, np.where(wall, D, np.float32(np.inf)))

        # Soffits of covered walkways.
        r1 = self.ceil_rows
        cgx, cgy = self.ceil_gx[:r1], self.ceil_gy[:r1]
        cmx = ((x + c * cgx - s * cgy) - w.origin[0]) / CEIL_RES_M
        cmy = ((y + s * cgx + c * cgy) - w.origin[1]) / CEIL_RES_M
        cmx = np.nan_to_num(cmx, nan=-10.0).astype(np.float32)
        cmy = np.nan_to_num(cmy, nan=-10.0).astype(np.float32)
        covered = cv2.remap(w.ceiling_mask, cmx, cmy, cv2.INTER_NEAREST, borderValue=0) > 0
        ceil = np.zeros((H, W), bool)
        ceil[:r1] = covered & (self.ceil_dist[:r1] < D[:r1])
        wall &= ~ceil
        depth[:r1] = np.where(ceil[:r1], self.ceil_dist[:r1], depth[:r1])

        # Colours.
        rgb = self._sky(lighting).copy()
        mapx = col_bin[b]
        mapy = row_bin[b] - z / tx.TEXEL_M
        wall_rgb = cv2.remap(w.atlas, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        np.copyto(rgb, wall_rgb, where=wall[..., None])
        if ceil.any():
            ceil_rgb = cv2.remap(w.ceiling_rgb, cmx, cmy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            np.copyto(rgb[:r1], ceil_rgb, where=ceil[:r1, ..., None])
        r0 = self.floor_row0
        gx, gy = self.floor_gx[r0:], self.floor_gy[r0:]
        wx = x + c * gx - s * gy
        wy = y + s * gx + c * gy
        fmx = np.nan_to_num((wx - w.origin[0]) / RES_M, nan=-10.0).astype(np.float32)
        fmy = np.nan_to_num((wy - w.origin[1]) / RES_M, nan=-10.0).astype(np.float32)
        floor_rgb = cv2.remap(w.floor_rgb, fmx, fmy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        np.copyto(rgb[r0:], floor_rgb, where=floor[r0:, ..., None])
        sem = np.full((H, W), SEM_SKY, np.uint8)
        sem[wall] = SEM_WALL
        floor_sem = cv2.remap(w.floor_sem, fmx, fmy, cv2.INTER_NEAREST, borderValue=SEM_WALL)
        np.copyto(sem[r0:], floor_sem, where=floor[r0:])

        # Lighting factors: floor shadows, wall orientation, vignette.
        az, el = lighting.sun()
        shade = np.ones((H, W), np.float32)
        if lighting.shadow > 0:
            sh = w.shadow_raster(az, el)
            smx = fmx * (RES_M / CEIL_RES_M)
            smy = fmy * (RES_M / CEIL_RES_M)
            fshade = 1.0 - 0.55 * lighting.shadow * cv2.remap(sh, smx, smy, cv2.INTER_LINEAR, borderValue=0.0)
            np.copyto(shade[r0:], fshade, where=floor[r0:])
            sun_h = np.array([math.sin(math.radians(az)), math.cos(math.radians(az))])
            lit = np.clip(w.walls.normal @ sun_h, 0, 1) * math.cos(math.radians(el))
            seg_shade = (1.0 - lighting.shadow * 0.45 * (1.0 - lit)).astype(np.float32)
            np.copyto(shade, seg_shade[sid][b], where=wall)
        shade[ceil] = 0.8

        # Handrails (see-through: rails and posts only).
        if len(w.rails):
            tr, rid, rfrac = self._cast(cam_xy, dirs, w.rails.p0, w.rails.p1)
            rlen = np.linalg.norm(w.rails.p1 - w.rails.p0, axis=1).astype(np.float32)
            post_bin = (np.mod(rfrac * rlen[rid] + 0.01, 0.5) < 0.05) & np.isfinite(tr)
            Dr = tr[b]
            zr = self.h + self.slope * Dr
            rail = (Dr < depth) & (((zr > 0.86) & (zr < 0.95)) | ((zr > 0.45) & (zr < 0.5))
                                   | (post_bin[b] & (zr >= 0) & (zr < 0.95)))
            if rail.any():
                rgb[rail] = (150, 152, 158)
                sem[rail] = SEM_WALL
                depth = np.where(rail, Dr, depth)
                shade[rail] = 1.0

        # Actors, far to near with a depth test.
        self._paint_actors(rgb, sem, depth, shade, (x, y, th), obstacles)

        # Light and sensor.
        gains = colour_gains(lighting.colour_temperature_k) * np.float32(lighting.brightness)
        shade *= 1.0 - np.float32(lighting.vignette) * self.radial2
        img = rgb.astype(np.float32)
        img *= shade[..., None]
        img *= gains
        if lighting.noise_sigma > 0:
            oy, ox = int(rng.integers(0, 64)), int(rng.integers(0, 64))
            noise = self._noise_bank[oy:oy + H, ox:ox + W].astype(np.float32)
            img += noise * np.float32(lighting.noise_sigma / 32.0)
        out = np.clip(img, 0, 255).astype(np.uint8)

        labels, info = self._labels((x, y, th), sem)
        return Frame(out, sem if with_semantic else None, labels, (x, y, th), info,
                     depth.astype(np.float32) if with_depth else None)

    # -- pieces ------------------------------------------------------------------

    def _sky(self, lighting: Lighting) -> np.ndarray:
        az, el = lighting.sun()
        key = (round(el / 5.0),)
        img = self._sky_cache.get(key)
        if img is None:
            day = float(np.clip((el - 5.0) / 35.0, 0.0, 1.0))
            zen = np.array([60, 70, 120]) * (1 - day) + np.array([70, 130, 215]) * day
            hor = np.array([235, 175, 130]) * (1 - day) + np.array([200, 220, 238]) * day
            t = np.clip(self.elev / 50.0, 0, 1)[..., None]
            img = (hor * (1 - t) + zen * t).astype(np.uint8)
            if len(self._sky_cache) > 32:
                self._sky_cache.clear()
            self._sky_cache[key] = img
        return img

    def _paint_actors(self, rgb, sem, depth, shade, pose, obstacles) -> None:
        x, y, th = pose
        cam = self.camera
        H, W = cam.height, cam.width
        c, s = math.cos(th), math.sin(th)
        items = []
        for ob in obstacles:
            dx, dy = ob.xy[0] - x, ob.xy[1] - y
            px, py = c * dx + s * dy, -s * dx + c * dy  # robot frame
            qx = px - cam.forward_offset_m
            dist = math.hypot(qx, py)
            if qx < -ob.radius or dist > MAX_RANGE_M:
                continue
            items.append((dist, ob, px, py))
        items.sort(key=lambda it: -it[0])
        for dist, ob, px, py in items:
            r = ob.radius
            xs = np.array([px - r, px + r, px - r, px + r] * 2)
            ys = np.array([py - r, py - r, py + r, py + r] * 2)
            zs = np.array([0.0] * 4 + [ob.height] * 4)
            u, v = cam.point_to_pixel(xs, ys, zs)
            if np.any(~np.isfinite(u)) or dist < r + 0.3:
                u0, u1, v0, v1 = 0, W, 0, H
            else:
                u0, u1 = max(0, int(np.floor(u.min())) - 1), min(W, int(np.ceil(u.max())) + 2)
                v0, v1 = max(0, int(np.floor(v.min())) - 1), min(H, int(np.ceil(v.max())) + 2)
            if u0 >= u1 or v0 >= v1:
                continue
            sl = (slice(v0, v1), slice(u0, u1))
            ux, uy, k = self.ux[sl], self.uy[sl], self.slope[sl]
            qx, qy = px - cam.forward_offset_m, py
            along = qx * ux + qy * uy
            perp = qx * uy - qy * ux  # signed: + = centre to the right of the ray
            inside = np.abs(perp) < r
            t = along - np.sqrt(np.maximum(r * r - perp * perp, 0.0))
            t = np.maximum(t, 0.01)
            zz = self.h + k * t
            hit = inside & (along > 0) & (zz >= 0) & (zz <= ob.height) & (t < depth[sl])
            if not hit.any():
                continue
            rel = np.abs(perp) / r
            kind = getattr(ob, "kind", "person")
            region_rgb = rgb[sl]
            region_shade = shade[sl]
            if kind == "person":
                hz = zz / ob.height
                head = hz > 0.87
                neck = (hz > 0.82) & ~head
                legs = hz < 0.48
                gap = legs & (hz > 0.04) & (rel < 0.14)
                body = hit & ~((head & (rel > 0.45)) | (neck & (rel > 0.3)) | gap | (legs & (rel > 0.85)))
                colour = np.empty(hz.shape + (3,), np.float32)
                colour[:] = ob.shirt
                colour[legs] = ob.trousers
                colour[hz < 0.04] = (35, 30, 30)
                colour[neck | head] = ob.skin
                colour[hz > 0.95] = ob.hair
                mask = body
                sem_class = SEM_PERSON
            else:
                colour = np.empty(zz.shape + (3,), np.float32)
                colour[:] = ob.colour
                sem_class = SEM_OBJECT
                if kind == "table":
                    top = zz > ob.height - 0.05
                    stem = rel < 0.12
                    solid = hit & (top | stem)
                    under = hit & ~solid
                    colour[stem & ~top] = (60, 60, 60)
                elif kind == "chair":
                    hx, hy = math.cos(getattr(ob, "heading", 0.0) - th), math.sin(getattr(ob, "heading", 0.0) - th)
                    # point on the cylinder: camera + t * dir, relative to centre
                    rx = cam.forward_offset_m + t * ux - px
                    ry = t * uy - py
                    back = (rx * hx + ry * hy) < -0.3 * r
                    seat = (zz > 0.42) & (zz < 0.48)
                    solid = hit & (seat | (back & (zz >= 0.48)))
                    under = hit & (zz <= 0.42) & ~solid
                else:
                    solid = hit
                    under = np.zeros_like(hit)
                mask = solid
                region_shade[under] *= 0.45  # the shade under furniture; not driveable either
                sem[sl][under] = SEM_OBJECT
                depth[sl][under] = t[under]
            cyl = (0.65 + 0.35 * np.sqrt(np.clip(1 - rel * rel, 0, 1))).astype(np.float32)
            region_rgb[mask] = colour[mask].astype(np.uint8)
            region_shade[mask] = cyl[mask]
            sem[sl][mask] = sem_class
            depth[sl][mask] = t[mask]

    def _labels(self, pose, sem: np.ndarray) -> tuple[Labels, PoseInfo]:
        H, W = sem.shape
        info = self.world.locate(pose, front_m=self.front_m)
        drive = (sem == SEM_FLOOR)[::-1]
        n = np.where(drive.all(axis=0), H, np.argmin(drive, axis=0))
        slices = W // N_SLICES
        driveable = (n[: slices * N_SLICES].reshape(N_SLICES, slices).min(axis=1) / H).astype(np.float32)
        goal = self.goal_point(pose, info) if info.hallway is not None else None
        return Labels(info.hallway, driveable, info.intersection, goal), info

    def goal_point(self, pose, info: PoseInfo | None = None):
        """Normalised image point of the hallway's far end (module docstring), or None."""
        info = info or self.world.locate(pose, front_m=self.front_m)
        if info.hallway is None:
            return None
        x, y, th = pose
        d = self.world.map.directed[info.hallway]
        cam = self.camera
        c, s = math.cos(th), math.sin(th)
        cam_xy = np.array([x + c * cam.forward_offset_m, y + s * cam.forward_offset_m])
        ss = np.append(np.arange(max(info.s, 0.0), d.length, 0.5), d.length)
        pts = np.array([d.point_at(v) for v in ss])
        visible = self._line_of_sight(cam_xy, pts)
        blocked = np.flatnonzero(~visible)
        goal = pts[-1] if len(blocked) == 0 else pts[max(blocked[0] - 1, 0)]
        dx, dy = goal[0] - x, goal[1] - y
        px, py = c * dx + s * dy, -s * dx + c * dy
        u, v = cam.point_to_pixel(px, py, 0.0)
        if not (np.isfinite(u) and np.isfinite(v)):
            return None
        gu, gv = float(u) / cam.width, float(v) / cam.height
        if not (0.0 <= gu <= 1.0 and 0.0 <= gv <= 1.0):
            return None
        return (gu, gv)

    def _line_of_sight(self, origin: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """For each point, True when no wall segment crosses the line from ``origin``."""
        p0, p1 = self.world.walls.p0, self.world.walls.p1
        e = p1 - p0
        d = pts - origin  # (k, 2)
        wv = p0 - origin  # (n, 2)
        den = d[:, 0:1] * e[:, 1] - d[:, 1:2] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]) / den
            a = (wv[:, 0] * d[:, 1:2] - wv[:, 1] * d[:, 0:1]) / den
        cross = (t > 1e-6) & (t < 1.0 - 1e-6) & (a >= 0) & (a <= 1)
        return ~cross.any(axis=1)


def rgb_to_uyvy_1080p(rgb: np.ndarray) -> bytes:
    """RGB frame -> 1920x1080 UYVY bytes (what a Jetson CSI camera delivers); see shared.camera."""
    from hallnav.shared.camera import rgb_to_uyvy_1080p as convert

    return convert(rgb)
