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

This module is the render pass; the per-camera tables and the ray caster are
render_rays.py's, the labels (paper A §3) render_labels.py's, the scene
lighting lighting.py's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hallnav.shared.camera import CameraModel
from hallnav.sim import textures as tx
from hallnav.sim.lighting import Lighting, colour_gains
from hallnav.sim.render_labels import Labeller, Labels
from hallnav.sim.render_rays import MAX_RANGE_M, N_BINS, RayTables
from hallnav.sim.world import CEIL_RES_M, RES_M, SEM_OBJECT, SEM_PERSON, SEM_WALL, SHADOW_RES_M, PoseInfo, World


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    semantic: np.ndarray | None  # (H, W) uint8, world.SEM_*
    labels: Labels
    pose: tuple[float, float, float]
    truth: PoseInfo | None = None
    depth: np.ndarray | None = field(default=None, repr=False)  # (H, W) float32 horizontal metres; inf = sky


class Renderer(RayTables, Labeller):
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
               with_semantic: bool = True, with_depth: bool = False) -> Frame:
        """Render and label the frame seen from ``pose`` (x, y, theta: world metres, rad CCW from +x).

        ``obstacles``: pedestrians / furniture (anything with xy, radius, height,
        kind). ``rng`` drives the sensor noise; None derives it from the pose, so
        the same pose and lighting always give the same bytes.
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
        c, s = math.cos(th), math.sin(th)
        cam_xy = np.array([x + c * cam.forward_offset_m, y + s * cam.forward_offset_m])
        dirs = self.bin_dir @ np.array([[c, s], [-s, c]])

        # Walls: one ray per bearing bin, then per pixel by bin (a nearest-neighbour remap of a bin table).
        tw, sid, frac = self._cast(cam_xy, dirs, w.walls.p0, w.walls.p1, (c, s))
        tw = np.minimum(tw, np.float32(1e4))
        bm = self._bin_maps[0]
        D = cv2.remap(np.ascontiguousarray(tw[None]), bm, None, cv2.INTER_NEAREST)
        hgt = cv2.remap(np.ascontiguousarray(w.walls.height[sid][None].astype(np.float32)), bm, None, cv2.INTER_NEAREST)
        tex = np.empty((1, N_BINS, 2), np.float32)  # atlas (x = height row, y = position along the wall)
        tex[0, :, 0] = w.walls.atlas_y[sid] + tx.WALL_TEX_H_M / tx.TEXEL_M
        tex[0, :, 1] = w.walls.atlas_x[sid] + frac * self._seg_len[sid] / tx.TEXEL_M
        tex_map = cv2.remap(tex, bm, None, cv2.INTER_NEAREST)
        z = self.slope * D
        z += np.float32(self.h)
        floor = self.floor_dist < D
        wall = z <= hgt
        wall &= ~floor

        # Soffits of covered walkways (rows that look up).
        r1 = self.ceil_rows
        cmx = cv2.addWeighted(self.ceil_gx[:r1], c / CEIL_RES_M, self.ceil_gy[:r1], -s / CEIL_RES_M,
                              (x - w.origin[0]) / CEIL_RES_M)
        cmy = cv2.addWeighted(self.ceil_gx[:r1], s / CEIL_RES_M, self.ceil_gy[:r1], c / CEIL_RES_M,
                              (y - w.origin[1]) / CEIL_RES_M)
        ceil_top = cv2.remap(w.ceiling_mask, cmx, cmy, cv2.INTER_NEAREST, borderValue=0).view(bool)
        ceil_top &= self.ceil_dist[:r1] < D[:r1]
        any_ceil = bool(ceil_top.any())
        if any_ceil:
            wall[:r1] &= ~ceil_top

        # Colours: sky, then walls, soffits, floor.
        rgb = self._rgb_buf  # reused work buffers: fresh 1 MB arrays each frame cost page faults
        np.copyto(rgb, self._sky(lighting))
        tex_map[..., 0] -= z * np.float32(1.0 / tx.TEXEL_M)
        wall8 = wall.view(np.uint8)
        masked = np.zeros_like(tex_map)  # non-wall pixels read texel (0, 0): cached, and never shown
        cv2.copyTo(tex_map, wall8, masked)
        m1, m2 = cv2.convertMaps(masked, None, cv2.CV_16SC2)
        wall_rgb = cv2.remap(w.atlas, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        cv2.copyTo(wall_rgb, wall8, rgb)
        if any_ceil:
            m1, m2 = cv2.convertMaps(cmx, cmy, cv2.CV_16SC2)
            ceil_rgb = cv2.remap(w.ceiling_rgb, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            top = rgb[:r1]
            cv2.copyTo(ceil_rgb, ceil_top.view(np.uint8), top)
        r0 = self.floor_row0
        fgx, fgy = self.floor_gx[r0:], self.floor_gy[r0:]
        fmx = cv2.addWeighted(fgx, c / RES_M, fgy, -s / RES_M, (x - w.origin[0]) / RES_M)
        fmy = cv2.addWeighted(fgx, s / RES_M, fgy, c / RES_M, (y - w.origin[1]) / RES_M)
        fm1, fm2 = cv2.convertMaps(fmx, fmy, cv2.CV_16SC2)
        floor_rgb = cv2.remap(w.floor_rgb, fm1, fm2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        floor8 = floor[r0:].view(np.uint8)
        bottom = rgb[r0:]
        cv2.copyTo(floor_rgb, floor8, bottom)
        sem = wall8 * np.uint8(SEM_WALL)  # everything else starts as SEM_SKY (0)
        floor_sem = cv2.remap(w.floor_sem, fm1, fm2, cv2.INTER_NEAREST, borderValue=SEM_WALL)
        sem_bottom = sem[r0:]
        cv2.copyTo(floor_sem, floor8, sem_bottom)

        # Lighting factors: floor shadows, wall orientation.
        az, el = lighting.sun()
        shade = self._shade_buf
        shade.fill(1.0)
        if lighting.shadow > 0:
            k = np.float32(RES_M / SHADOW_RES_M)
            sm1, sm2 = cv2.convertMaps(fmx * k, fmy * k, cv2.CV_16SC2)
            sh = cv2.remap(w.shadow_raster(az, el), sm1, sm2, cv2.INTER_LINEAR, borderValue=0)
            fshade = cv2.addWeighted(sh, -0.55 * lighting.shadow / 255.0, sh, 0.0, 1.0, dtype=cv2.CV_32F)
            shade_bottom = shade[r0:]
            cv2.copyTo(fshade, floor8, shade_bottom)
            sun_h = np.array([math.sin(math.radians(az)), math.cos(math.radians(az))])
            lit = np.clip(w.walls.normal @ sun_h, 0, 1) * math.cos(math.radians(el))
            seg_shade = (1.0 - lighting.shadow * 0.45 * (1.0 - lit)).astype(np.float32)
            sh_bins = np.ascontiguousarray(seg_shade[sid][None])
            cv2.copyTo(cv2.remap(sh_bins, self._bin_maps[0], None, cv2.INTER_NEAREST), wall8, shade)
        if any_ceil:
            shade[:r1][ceil_top] = 0.8

        # Depth of the static scene (horizontal metres); sky is infinitely far.
        sky = ~(floor | wall)
        if any_ceil:
            sky[:r1] &= ~ceil_top
        scene = _Depth(D, self.floor_dist, self.ceil_dist, sky, ceil_top if any_ceil else None, r1)

        # Handrails (see-through: rails and posts only).
        if len(w.rails):
            tr, rid, rfrac = self._cast(cam_xy, dirs, w.rails.p0, w.rails.p1, (c, s))
            hit_bins = np.isfinite(tr)
            if hit_bins.any():
                r_d = np.minimum(tr, np.float32(1e4))[None]
                r_post = ((np.mod(rfrac * self._rail_len[rid] + 0.01, 0.5) < 0.05) & hit_bins).astype(np.uint8)[None]
                # Only rows whose slope can reach a rail (0..0.95 m) at the nearest rail distance.
                d_min = float(r_d.min())
                lo, hi = -self.h / d_min, (0.95 - self.h) / d_min
                rows = np.flatnonzero((self.row_slope_max >= lo) & (self.row_slope_min <= hi))
                ra, rb = int(rows[0]), int(rows[-1]) + 1
                bm_rows = self._bin_maps[0][ra:rb]
                Dr = cv2.remap(r_d, bm_rows, None, cv2.INTER_NEAREST)
                post = cv2.remap(r_post, bm_rows, None, cv2.INTER_NEAREST)
                k = self.slope[ra:rb]
                zr = k * Dr
                zr += np.float32(self.h)
                rail = (((zr > 0.86) & (zr < 0.95)) | ((zr > 0.45) & (zr < 0.5))
                        | ((post > 0) & (zr >= 0) & (zr < 0.95)))
                rail &= Dr < np.minimum(D[ra:rb], self.floor_dist[ra:rb])
                if rail.any():
                    full = np.zeros((H, W), bool)
                    full[ra:rb] = rail
                    rail8 = full.view(np.uint8)
                    cv2.copyTo(np.full_like(rgb, (150, 152, 158)), rail8, rgb)
                    cv2.copyTo(np.full_like(sem, SEM_WALL), rail8, sem)
                    cv2.copyTo(np.ones_like(shade), rail8, shade)
                    scene.override(rail, Dr, (slice(ra, rb), slice(None)))

        # Actors, far to near, depth-tested against the scene.
        self._paint_actors(rgb, sem, scene, shade, (x, y, th), obstacles, tw, w.walls.height[sid])

        # Light and sensor: per-pixel shade x vignette x colour temperature x brightness, plus noise.
        gains = colour_gains(lighting.colour_temperature_k) * np.float32(lighting.brightness)
        if lighting.vignette > 0:
            shade *= self._vignette(lighting.vignette)
        img = cv2.multiply(rgb, cv2.merge([shade, shade, shade]), dtype=cv2.CV_32F)
        img = cv2.multiply(img, (float(gains[0]), float(gains[1]), float(gains[2]), 0.0))
        if lighting.noise_sigma > 0:
            oy, ox = int(rng.integers(0, 64)), int(rng.integers(0, 64))
            img = cv2.scaleAdd(self._noise_bank[oy:oy + H, ox:ox + W], lighting.noise_sigma / 32.0, img)
        out = cv2.convertScaleAbs(np.maximum(img, 0.0, out=img))  # rounds and saturates to uint8

        labels, info = self._labels((x, y, th), sem)
        depth = scene.full() if with_depth else None
        return Frame(out, sem if with_semantic else None, labels, (x, y, th), info, depth)

    def _vignette(self, strength: float) -> np.ndarray:
        key = round(strength, 3)
        if getattr(self, "_vig_key", None) != key:
            self._vig_key = key
            self._vig = (1.0 - np.float32(key) * self.radial2).astype(np.float32)
        return self._vig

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

    def _paint_actors(self, rgb, sem, scene: _Depth, shade, pose, obstacles, tw, hgt_bin) -> None:
        x, y, th = pose
        cam = self.camera
        H, W = cam.height, cam.width
        c, s = math.cos(th), math.sin(th)
        fo = cam.forward_offset_m
        tan_span = self.tan_hi - self.tan_lo
        items = []
        for ob in obstacles:
            dx, dy = ob.xy[0] - x, ob.xy[1] - y
            px, py = c * dx + s * dy, -s * dx + c * dy  # robot frame
            qx = px - fo
            dist = math.hypot(qx, py)
            r = ob.radius
            if qx < -r or dist > MAX_RANGE_M:
                continue
            if qx > r:  # cull by field of view and by tall walls in front
                half = math.asin(min(1.0, r / dist))
                bearing = math.atan2(py, qx)
                lo = math.tan(max(bearing - half, -1.5))
                hi = math.tan(min(bearing + half, 1.5))
                if hi < self.tan_lo or lo > self.tan_hi:
                    continue
                b0 = int(np.clip((lo - self.tan_lo) / tan_span * (N_BINS - 1), 0, N_BINS - 1))
                b1 = int(np.clip((hi - self.tan_lo) / tan_span * (N_BINS - 1), 0, N_BINS - 1)) + 1
                if np.all(tw[b0:b1] < dist - r) and np.all(hgt_bin[b0:b1] >= ob.height):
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
            qx, qy = np.float32(px - fo), np.float32(py)
            along = qx * ux + qy * uy
            perp = qx * uy - qy * ux  # signed distance of the axis from the ray
            inside = np.abs(perp) < r
            t = along - np.sqrt(np.maximum(np.float32(r * r) - perp * perp, 0.0))
            t = np.maximum(t, np.float32(0.01))
            zz = np.float32(self.h) + k * t
            hit = inside & (along > 0) & (zz >= 0) & (zz <= ob.height) & (t < scene.region(sl))
            if not hit.any():
                continue
            rel = np.abs(perp) / np.float32(r)
            kind = getattr(ob, "kind", "person")
            region_rgb = rgb[sl]
            region_shade = shade[sl]
            region_sem = sem[sl]
            if kind == "person":
                hz = zz / np.float32(ob.height)
                head = hz > 0.87
                neck = (hz > 0.82) & ~head
                legs = hz < 0.48
                gap = legs & (hz > 0.04) & (rel < 0.14)
                mask = hit & ~((head & (rel > 0.45)) | (neck & (rel > 0.3)) | gap | (legs & (rel > 0.85)))
                colour = np.empty(hz.shape + (3,), np.uint8)
                colour[:] = ob.shirt
                colour[legs] = ob.trousers
                colour[hz < 0.04] = (35, 30, 30)
                colour[neck | head] = ob.skin
                colour[hz > 0.95] = ob.hair
                sem_class = SEM_PERSON
                under = None
            else:
                colour = np.empty(zz.shape + (3,), np.uint8)
                colour[:] = ob.colour
                sem_class = SEM_OBJECT
                if kind == "table":
                    top = zz > ob.height - 0.05
                    stem = rel < 0.12
                    mask = hit & (top | stem)
                    under = hit & ~mask
                    colour[stem & ~top] = (60, 60, 60)
                elif kind == "chair":
                    hx, hy = math.cos(getattr(ob, "heading", 0.0) - th), math.sin(getattr(ob, "heading", 0.0) - th)
                    rx = fo + t * ux - px  # hit point relative to the chair centre, robot frame
                    ry = t * uy - py
                    back = (rx * hx + ry * hy) < -0.3 * r
                    seat = (zz > 0.42) & (zz < 0.48)
                    mask = hit & (seat | (back & (zz >= 0.48)))
                    under = hit & (zz <= 0.42) & ~mask
                else:
                    mask = hit
                    under = None
                if under is not None and under.any():
                    region_shade[under] *= 0.45  # the shade under furniture; not driveable either
                    region_sem[under] = SEM_OBJECT
                    scene.override(under, t, sl)
            cyl = np.float32(0.65) + np.float32(0.35) * np.sqrt(np.clip(1 - rel * rel, 0, 1))
            m8 = mask.view(np.uint8)
            cv2_copy(colour, m8, region_rgb)
            cv2_copy(cyl, m8, region_shade)
            region_sem[mask] = sem_class
            scene.override(mask, t, sl)


class _Depth:
    """Horizontal depth of the static scene, computed lazily per region, with actor/rail overrides."""

    def __init__(self, wall_d, floor_d, ceil_d, sky, ceil_top, r1):
        self.wall_d, self.floor_d, self.ceil_d = wall_d, floor_d, ceil_d
        self.sky, self.ceil_top, self.r1 = sky, ceil_top, r1
        self.over = None

    def region(self, sl) -> np.ndarray:
        d = np.minimum(self.wall_d[sl], self.floor_d[sl])
        d[self.sky[sl]] = np.inf
        if self.ceil_top is not None:
            rows = sl[0]
            top = slice(rows.start, min(rows.stop, self.r1))
            if top.start < top.stop:
                sub = (top, sl[1])
                n = top.stop - top.start
                d[:n] = np.where(self.ceil_top[sub], self.ceil_d[sub], d[:n])
        if self.over is not None:
            np.minimum(d, self.over[sl], out=d)
        return d

    def override(self, mask, t, sl=(slice(None), slice(None))) -> None:
        if self.over is None:
            self.over = np.full(self.wall_d.shape, np.inf, np.float32)
        region = self.over[sl]
        region[mask] = np.minimum(region[mask], t[mask])

    def full(self) -> np.ndarray:
        return self.region((slice(None), slice(None))).astype(np.float32)


def cv2_copy(src, mask8, dst) -> None:
    import cv2

    if dst.flags.c_contiguous:
        cv2.copyTo(src, mask8, dst)
    else:
        m = mask8.view(bool)
        dst[m] = src[m]


def rgb_to_uyvy_1080p(rgb: np.ndarray) -> bytes:
    """RGB frame -> 1920x1080 UYVY bytes (what a Jetson CSI camera delivers); see shared.camera."""
    from hallnav.shared.camera import rgb_to_uyvy_1080p as convert

    return convert(rgb)
