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

This module is the render pass; the per-camera tables, work buffers and the
ray caster are render_rays.py's, the actors render_actors.py's, the labels
(paper A §3) render_labels.py's, the scene lighting lighting.py's. The pass
must keep its bytes: tests/sim/test_render_golden.py holds frames' hashes, so
a faster pass computes each value with the same operations in the same order,
only over fewer pixels or into reused buffers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hallnav.shared.camera import CameraModel
from hallnav.sim import textures as tx
from hallnav.sim.lighting import Lighting, colour_gains
from hallnav.sim.render_actors import ActorPainter, SceneDepth
from hallnav.sim.render_labels import DenseLabels, Labeller, Labels
from hallnav.sim.render_rays import N_BINS, RayTables
from hallnav.sim.world import CEIL_RES_M, RES_M, SEM_WALL, SHADOW_RES_M, PoseInfo, World

_RAIL_RGB = np.array((150, 152, 158), np.uint8)


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    semantic: np.ndarray | None  # (H, W) uint8, world.SEM_*
    labels: Labels
    pose: tuple[float, float, float]
    truth: PoseInfo | None = None
    depth: np.ndarray | None = field(default=None, repr=False)  # (H, W) float32 horizontal metres; inf = sky
    instances: np.ndarray | None = field(default=None, repr=False)  # (H, W) uint16: 1 + index in obstacles; 0
    dense: DenseLabels | None = field(default=None, repr=False)  # class map, depth, boxes (render_labels.py)


class Renderer(RayTables, Labeller, ActorPainter):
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

    # -- main entry --------------------------------------------------------------

    def render(self, pose, obstacles=(), lighting: Lighting | None = None, rng: np.random.Generator | None = None,
               with_semantic: bool = True, with_depth: bool = False, with_dense: bool = False) -> Frame:
        """Render and label the frame seen from ``pose`` (x, y, theta: world metres, rad CCW from +x).

        ``obstacles``: pedestrians / furniture (anything with xy, radius, height,
        kind). ``rng`` drives the sensor noise; None derives it from the pose, so
        the same pose and lighting always give the same bytes. ``with_dense``
        adds the depth, the actors' instance map and the dense labels (class
        map, depth, object boxes); the colours and labels stay the same bytes.
        """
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
        b = self._work  # every (H, W) intermediate lives in a buffer reused frame after frame
        c, s = math.cos(th), math.sin(th)
        cam_xy = np.array([x + c * cam.forward_offset_m, y + s * cam.forward_offset_m])
        dirs = self.bin_dir @ np.array([[c, s], [-s, c]])

        # Walls: one ray per bearing bin, then per pixel by bin (one gather of a four-column bin table).
        tw, sid, frac = self._cast(cam_xy, dirs, w.walls.p0, w.walls.p1, (c, s))
        tw = np.minimum(tw, np.float32(1e4))
        hgt_bin = w.walls.height[sid]
        bins = np.empty((N_BINS, 4), np.float32)  # wall distance, height, atlas (x = height row, y = along)
        bins[:, 0] = tw
        bins[:, 1] = hgt_bin
        bins[:, 2] = w.walls.atlas_y[sid] + tx.WALL_TEX_H_M / tx.TEXEL_M
        bins[:, 3] = w.walls.atlas_x[sid] + frac * self._seg_len[sid] / tx.TEXEL_M
        D, hgt, mx, my = cv2.split(np.take(bins, self.bin_flat, axis=0).reshape(H, W, 4), [b.D, b.hgt, b.mx, b.my])
        z = np.multiply(self.slope, D, out=b.z)
        z += np.float32(self.h)
        floor = np.less(self.floor_dist, D, out=b.floor)
        wall = np.greater(np.less_equal(z, hgt, out=b.wall), floor, out=b.wall)  # z <= hgt and not floor

        # Soffits of covered walkways (rows that look up).
        r1 = self.ceil_rows
        cmx = cv2.addWeighted(self.ceil_gx[:r1], c / CEIL_RES_M, self.ceil_gy[:r1], -s / CEIL_RES_M,
                              (x - w.origin[0]) / CEIL_RES_M, dst=b.cmx)
        cmy = cv2.addWeighted(self.ceil_gx[:r1], s / CEIL_RES_M, self.ceil_gy[:r1], c / CEIL_RES_M,
                              (y - w.origin[1]) / CEIL_RES_M, dst=b.cmy)
        ceil_top = cv2.remap(w.ceiling_mask, cmx, cmy, cv2.INTER_NEAREST, dst=b.ceil_top, borderValue=0).view(bool)
        ceil_top &= np.less(self.ceil_dist[:r1], D[:r1], out=b.ceil_near)
        any_ceil = bool(ceil_top.any())
        if any_ceil:
            np.greater(wall[:r1], ceil_top, out=wall[:r1])

        # Colours: sky, then walls, soffits, floor.
        rgb = b.rgb
        np.copyto(rgb, self._sky(lighting))
        wall8 = wall.view(np.uint8)
        # Atlas coordinates: pixels that are not wall are sent to texel (0, 0), and so are those of the
        # floor and soffits below: they are never shown, and reading one cached texel is cheaper.
        mx -= np.multiply(z, np.float32(1.0 / tx.TEXEL_M), out=b.tmp)
        m1, m2 = cv2.convertMaps(np.multiply(mx, wall, out=mx), np.multiply(my, wall, out=my), cv2.CV_16SC2,
                                 b.m1, b.m2)
        wall_rgb = cv2.remap(w.atlas, m1, m2, cv2.INTER_LINEAR, dst=b.rgb_tmp, borderMode=cv2.BORDER_REPLICATE)
        cv2.copyTo(wall_rgb, wall8, rgb)
        if any_ceil:
            m1, m2 = cv2.convertMaps(np.multiply(cmx, ceil_top, out=cmx), np.multiply(cmy, ceil_top, out=cmy),
                                     cv2.CV_16SC2, b.m1[:r1], b.m2[:r1])
            ceil_rgb = cv2.remap(w.ceiling_rgb, m1, m2, cv2.INTER_LINEAR, dst=b.rgb_tmp[:r1],
                                 borderMode=cv2.BORDER_REPLICATE)
            cv2.copyTo(ceil_rgb, ceil_top.view(np.uint8), rgb[:r1])
        r0 = self.floor_row0
        fgx, fgy = self.floor_gx[r0:], self.floor_gy[r0:]
        fmx = cv2.addWeighted(fgx, c / RES_M, fgy, -s / RES_M, (x - w.origin[0]) / RES_M, dst=b.fmx)
        fmy = cv2.addWeighted(fgx, s / RES_M, fgy, c / RES_M, (y - w.origin[1]) / RES_M, dst=b.fmy)
        floor_r0 = floor[r0:]
        fmx = np.multiply(fmx, floor_r0, out=fmx)
        fmy = np.multiply(fmy, floor_r0, out=fmy)
        fm1, fm2 = cv2.convertMaps(fmx, fmy, cv2.CV_16SC2, b.m1[r0:], b.m2[r0:])
        floor_rgb = cv2.remap(w.floor_rgb, fm1, fm2, cv2.INTER_LINEAR, dst=b.rgb_tmp[r0:],
                              borderMode=cv2.BORDER_REPLICATE)
        floor8 = floor_r0.view(np.uint8)
        cv2.copyTo(floor_rgb, floor8, rgb[r0:])
        sem = wall8 * np.uint8(SEM_WALL)  # everything else starts as SEM_SKY (0); a fresh array: the frame keeps it
        floor_sem = cv2.remap(w.floor_sem, fm1, fm2, cv2.INTER_NEAREST, dst=b.u8_tmp[r0:], borderValue=SEM_WALL)
        cv2.copyTo(floor_sem, floor8, sem[r0:])

        # Lighting factors: floor shadows, wall orientation.
        az, el = lighting.sun()
        shade = b.shade
        shade.fill(1.0)
        if lighting.shadow > 0:
            k = np.float32(RES_M / SHADOW_RES_M)
            sm1, sm2 = cv2.convertMaps(np.multiply(fmx, k, out=b.fmx), np.multiply(fmy, k, out=b.fmy),
                                       cv2.CV_16SC2, b.m1[r0:], b.m2[r0:])
            sh = cv2.remap(w.shadow_raster(az, el), sm1, sm2, cv2.INTER_LINEAR, dst=b.u8_tmp[r0:], borderValue=0)
            fshade = cv2.addWeighted(sh, -0.55 * lighting.shadow / 255.0, sh, 0.0, 1.0, dst=b.tmp[r0:],
                                     dtype=cv2.CV_32F)
            cv2.copyTo(fshade, floor8, shade[r0:])
            sun_h = np.array([math.sin(math.radians(az)), math.cos(math.radians(az))])
            lit = np.clip(w.walls.normal @ sun_h, 0, 1) * math.cos(math.radians(el))
            seg_shade = (1.0 - lighting.shadow * 0.45 * (1.0 - lit)).astype(np.float32)
            cv2.copyTo(self._per_pixel(seg_shade[sid], b.tmp), wall8, shade)
        if any_ceil:
            np.copyto(shade[:r1], np.float32(0.8), where=ceil_top)

        # Depth of the static scene (horizontal metres); sky is infinitely far.
        sky = np.logical_not(np.logical_or(floor, wall, out=b.sky), out=b.sky)
        if any_ceil:
            np.greater(sky[:r1], ceil_top, out=sky[:r1])
        scene = SceneDepth(D, self.floor_dist, self.ceil_dist, sky, ceil_top if any_ceil else None, r1,
                           b.over, b.over_dirty)

        self._paint_rails(rgb, sem, shade, scene, cam_xy, dirs, (c, s), D)
        # Actors, far to near, depth-tested against the scene; the instance map says which actor each pixel is.
        ids = np.zeros((H, W), np.uint16) if with_dense else None
        if ids is not None:
            obstacles = list(obstacles)
        self._paint_actors(rgb, sem, scene, shade, (x, y, th), obstacles, tw, hgt_bin, ids)

        # Light and sensor: per-pixel shade x vignette x colour temperature x brightness, plus noise.
        gains = colour_gains(lighting.colour_temperature_k) * np.float32(lighting.brightness)
        if lighting.vignette > 0:
            shade *= self._vignette(lighting.vignette)
        img = cv2.multiply(rgb, cv2.cvtColor(shade, cv2.COLOR_GRAY2RGB, dst=b.shade3), dst=b.img, dtype=cv2.CV_32F)
        img = cv2.multiply(img, (float(gains[0]), float(gains[1]), float(gains[2]), 0.0), dst=b.img)
        if lighting.noise_sigma > 0:
            oy, ox = int(rng.integers(0, 64)), int(rng.integers(0, 64))
            img = cv2.scaleAdd(self._noise_bank[oy:oy + H, ox:ox + W], lighting.noise_sigma / 32.0, img, dst=b.img)
        out = cv2.convertScaleAbs(np.maximum(img, 0.0, out=img))  # rounds and saturates to uint8

        labels, info = self._labels((x, y, th), sem)
        depth = scene.full() if with_depth or with_dense else None
        dense = self._dense_labels((x, y, th), sem, ids, depth, obstacles) if ids is not None else None
        return Frame(out, sem if with_semantic else None, labels, (x, y, th), info, depth, ids, dense)

    def _per_pixel(self, per_bin: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The (H, W) image of a per-bin float32 table: each pixel takes its bearing bin's value."""
        import cv2

        return cv2.remap(np.ascontiguousarray(per_bin[None], dtype=np.float32), self._bin_maps[0], None,
                         cv2.INTER_NEAREST, dst=out)

    def _paint_rails(self, rgb, sem, shade, scene: SceneDepth, cam_xy, dirs, cs, D) -> None:
        """Handrails (see-through: rails and posts only), over the static scene."""
        import cv2

        w = self.world
        if not len(w.rails):
            return
        tr, rid, rfrac = self._cast(cam_xy, dirs, w.rails.p0, w.rails.p1, cs)
        hit_bins = np.isfinite(tr)
        if not hit_bins.any():
            return
        # Only rows whose slope can reach a rail (0..0.95 m) at the nearest rail distance, and only
        # columns with a bin that hits one: elsewhere no pixel can be rail.
        hits = np.flatnonzero(hit_bins)
        cols = np.flatnonzero((self.col_bin_max >= hits[0]) & (self.col_bin_min <= hits[-1]))
        d_min = float(np.minimum(tr, np.float32(1e4)).min())
        lo, hi = -self.h / d_min, (0.95 - self.h) / d_min
        rows = np.flatnonzero((self.row_slope_max >= lo) & (self.row_slope_min <= hi))
        box = slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)
        r_d = np.minimum(tr, np.float32(1e4))[None]
        r_post = ((np.mod(rfrac * self._rail_len[rid] + 0.01, 0.5) < 0.05) & hit_bins).astype(np.uint8)[None]
        bm_box = self._bin_maps[0][box]
        Dr = cv2.remap(r_d, bm_box, None, cv2.INTER_NEAREST)
        post = cv2.remap(r_post, bm_box, None, cv2.INTER_NEAREST)
        zr = self.slope[box] * Dr
        zr += np.float32(self.h)
        rail = (((zr > 0.86) & (zr < 0.95)) | ((zr > 0.45) & (zr < 0.5))
                | ((post > 0) & (zr >= 0) & (zr < 0.95)))
        rail &= Dr < np.minimum(D[box], self.floor_dist[box])
        if not rail.any():
            return
        np.copyto(rgb[box], _RAIL_RGB, where=rail[..., None])
        np.copyto(sem[box], np.uint8(SEM_WALL), where=rail)
        np.copyto(shade[box], np.float32(1.0), where=rail)
        scene.override(rail, Dr, box)

    def _vignette(self, strength: float) -> np.ndarray:
        key = round(strength, 3)
        cache = self.__dict__.setdefault("_vig_cache", {})  # a run cycles through a few lightings
        vig = cache.get(key)
        if vig is None:
            if len(cache) >= 16:  # 0.9 MB each
                cache.clear()
            vig = cache[key] = (1.0 - np.float32(key) * self.radial2).astype(np.float32)
        return vig

    # -- pieces ------------------------------------------------------------------

    def _sky(self, lighting: Lighting) -> np.ndarray:
        az, el = lighting.sun()
        key = int(round(el / 5.0))  # the sky is a pure function of this key: frames never depend on history
        img = self._sky_cache.get(key)
        if img is None:
            day = float(np.clip((key * 5.0 - 5.0) / 35.0, 0.0, 1.0))
            zen = np.array([60, 70, 120]) * (1 - day) + np.array([70, 130, 215]) * day
            hor = np.array([235, 175, 130]) * (1 - day) + np.array([200, 220, 238]) * day
            t = np.clip(self.elev / 50.0, 0, 1)[..., None]
            img = (hor * (1 - t) + zen * t).astype(np.uint8)
            if len(self._sky_cache) > 32:
                self._sky_cache.clear()
            self._sky_cache[key] = img
        return img


def rgb_to_uyvy_1080p(rgb: np.ndarray) -> bytes:
    """RGB frame -> 1920x1080 UYVY bytes (what a Jetson CSI camera delivers); see shared.camera."""
    from hallnav.shared.camera import rgb_to_uyvy_1080p as convert

    return convert(rgb)
