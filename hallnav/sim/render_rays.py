"""The renderer's per-camera tables and its ray caster (see render.py for the 2.5-D model).

Once per camera ``RayTables`` precomputes, per pixel, the bearing bin (``N_BINS``
bins uniform in tan(bearing)), the slope dz/dxy, the floor point the ray meets
(robot frame) and the soffit point; per frame ``_cast`` finds the nearest wall
segment on each bin ray. It is the part of ``Renderer`` that uses its
``camera`` and ``world``; nothing beyond ``MAX_RANGE_M`` is seen.
"""

from __future__ import annotations

import numpy as np

from hallnav.sim.world import CEILING_H_M

N_BINS = 1280
MAX_RANGE_M = 80.0


class WorkBuffers:
    """The per-frame intermediates of one camera, allocated once: fresh megabyte arrays every frame
    cost more than the arithmetic that fills them. Rows ``r0:`` see the floor, rows ``:r1`` the soffits."""

    def __init__(self, H: int, W: int, r0: int, r1: int):
        f32, u8 = np.float32, np.uint8
        self.D, self.hgt, self.z, self.mx, self.my, self.tmp, self.shade = (np.empty((H, W), f32) for _ in range(7))
        self.over, self.over_dirty = np.full((H, W), np.inf, f32), []  # see render_actors.SceneDepth
        self.floor, self.wall, self.sky = (np.empty((H, W), bool) for _ in range(3))
        self.cmx, self.cmy = np.empty((r1, W), f32), np.empty((r1, W), f32)
        self.ceil_top, self.ceil_near = np.empty((r1, W), u8), np.empty((r1, W), bool)
        self.fmx, self.fmy = np.empty((H - r0, W), f32), np.empty((H - r0, W), f32)
        self.m1, self.m2 = np.empty((H, W, 2), np.int16), np.empty((H, W), np.uint16)
        self.rgb, self.rgb_tmp, self.u8_tmp = np.empty((H, W, 3), u8), np.empty((H, W, 3), u8), np.empty((H, W), u8)
        self.shade3, self.img = np.empty((H, W, 3), f32), np.empty((H, W, 3), f32)


class RayTables:
    """Per-pixel ray tables of ``self.camera`` and the bin-ray caster against ``self.world``'s segments."""

    # -- per-camera tables -------------------------------------------------------

    def _precompute(self) -> None:
        import cv2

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
        self.bin_flat = idx.ravel().astype(np.intp)  # gather index of per-bin tables, one row per pixel
        self.col_bin_min, self.col_bin_max = idx.min(axis=0), idx.max(axis=0)
        self._bin_maps = cv2.convertMaps(idx.astype(np.float32), np.zeros(idx.shape, np.float32), cv2.CV_16SC2)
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
        # Floor points beyond MAX_RANGE_M are always hidden by walls: pin them near the camera so
        # the remap reads cached memory instead of clamping far-off coordinates.
        far = ~np.isfinite(df) | (df > MAX_RANGE_M)
        t = np.where(far, 0.0, t)
        self.floor_gx = (cam.forward_offset_m + t * d[..., 0]).astype(np.float32)
        self.floor_gy = (t * d[..., 1]).astype(np.float32)
        up = d[..., 2] > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where(up, (CEILING_H_M - h) / d[..., 2], np.nan)
            dc = np.where(up, tc * dxy, np.inf)
        self.ceil_dist = dc.astype(np.float32)
        tc = np.where(~np.isfinite(dc) | (dc > MAX_RANGE_M), 0.0, tc)
        self.ceil_gx = (cam.forward_offset_m + tc * d[..., 0]).astype(np.float32)
        self.ceil_gy = (tc * d[..., 1]).astype(np.float32)
        self.ceil_rows = int(H - np.argmax(up[::-1].any(axis=1)))  # rows < this may see the soffit
        yy, xx = (v - (H - 1) / 2) / (H / 2), (u - (W - 1) / 2) / (W / 2)
        self.radial2 = ((xx**2 + yy**2) / 2).astype(np.float32)
        self.row_slope_min = self.slope.min(axis=1)
        self.row_slope_max = self.slope.max(axis=1)
        self.elev = np.degrees(np.arctan(self.slope)).astype(np.float32)
        bank_rng = np.random.default_rng(12345)
        self._noise_bank = np.clip(bank_rng.normal(0, 32, (H + 64, W + 64, 3)), -127, 127).astype(np.int8)
        w = self.world
        self._seg_len = w.walls.length.astype(np.float32)
        self._rail_len = w.rails.length.astype(np.float32)
        self._noise_bank = (self._noise_bank.astype(np.float32))
        self._work = WorkBuffers(H, W, self.floor_row0, self.ceil_rows)

    # -- ray casting -------------------------------------------------------------

    def _cast(self, origin: np.ndarray, dirs: np.ndarray, p0: np.ndarray, p1: np.ndarray, cs):
        """Nearest hit of each bin ray (origin + t dir) on segments p0-p1: (t, segment index, fraction along).

        Segments wholly behind the camera, outside the field of view or out of
        range are culled first (bearing is monotonic along a segment in front).
        """
        n = len(dirs)
        none = (np.full(n, np.inf, np.float32), np.zeros(n, np.int32), np.zeros(n, np.float32))
        if len(p0) == 0:
            return none
        c, s = cs
        wa = p0 - origin
        wb = p1 - origin
        ax, ay = c * wa[:, 0] + s * wa[:, 1], -s * wa[:, 0] + c * wa[:, 1]  # camera-centred robot frame
        bx, by = c * wb[:, 0] + s * wb[:, 1], -s * wb[:, 0] + c * wb[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = ay / ax, by / bx
        front = (ax > 0.01) & (bx > 0.01)
        outside = front & (((ta > self.tan_hi) & (tb > self.tan_hi)) | ((ta < self.tan_lo) & (tb < self.tan_lo)))
        e = wb - wa
        tt = np.clip(-np.sum(wa * e, 1) / np.maximum(np.sum(e * e, 1), 1e-12), 0, 1)
        near = np.hypot(wa[:, 0] + tt * e[:, 0], wa[:, 1] + tt * e[:, 1])
        keep = np.flatnonzero(((ax > 0.01) | (bx > 0.01)) & ~outside & (near < MAX_RANGE_M))
        if len(keep) == 0:
            return none
        e = e[keep].astype(np.float32)
        wv = wa[keep].astype(np.float32)
        dx, dy = dirs[:, 0:1].astype(np.float32), dirs[:, 1:2].astype(np.float32)
        den = dx * e[:, 1]
        den -= dy * e[:, 0]
        cross_we = wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = np.divide(1.0, den, out=den)
            t = cross_we * inv
            a = dy * wv[:, 0]
            a -= dx * wv[:, 1]
            a *= inv
            bad = t <= 1e-4
            bad |= a < 0.0
            bad |= a > 1.0
            bad |= ~np.isfinite(t)
        np.copyto(t, np.float32(np.inf), where=bad)
        j = np.argmin(t, axis=1)
        rows = np.arange(n)
        return t[rows, j], keep[j].astype(np.int32), a[rows, j]
