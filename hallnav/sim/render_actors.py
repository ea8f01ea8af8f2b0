"""Actors in a rendered frame: pedestrians, tables and chairs painted over the static scene.

``ActorPainter`` is the part of ``Renderer`` that draws the cylinders of
actors.py far to near, each depth-tested against ``SceneDepth`` (the
horizontal distance of the walls, floor and soffits, lazily per region, plus
what rails and nearer actors already cover). It uses the renderer's camera and
per-pixel ray tables (render_rays.py); every pixel of an actor is a pure
function of its ray, so cropping the work to the actor's bounding box changes
no byte.
"""

from __future__ import annotations

import math

import numpy as np

from hallnav.sim.render_rays import MAX_RANGE_M, N_BINS
from hallnav.sim.world import SEM_OBJECT, SEM_PERSON

_SHOES = (35, 30, 30)
_TABLE_STEM = np.array((60, 60, 60), np.uint8)


class SceneDepth:
    """Horizontal depth of the static scene, computed lazily per region, with actor/rail overrides.

    ``over`` is an (H, W) float32 work buffer for the overrides that is inf
    wherever no override stands; ``dirty`` (a list kept with it) names the
    boxes the last frame wrote, which a new frame first resets to inf: a fill
    of the whole buffer costs more than most actors.
    """

    def __init__(self, wall_d, floor_d, ceil_d, sky, ceil_top, r1, over, dirty: list):
        self.wall_d, self.floor_d, self.ceil_d = wall_d, floor_d, ceil_d
        self.sky, self.ceil_top, self.r1 = sky, ceil_top, r1
        for sl in dirty:
            over[sl] = np.inf
        dirty.clear()
        self.over, self._dirty = over, dirty
        self._any = False

    def region(self, sl) -> np.ndarray:
        d = np.minimum(self.wall_d[sl], self.floor_d[sl])
        np.copyto(d, np.float32(np.inf), where=self.sky[sl])
        if self.ceil_top is not None:
            start, stop, _ = sl[0].indices(self.wall_d.shape[0])
            top = slice(start, min(stop, self.r1))
            if top.start < top.stop:
                sub = (top, sl[1])
                np.copyto(d[:top.stop - top.start], self.ceil_d[sub], where=self.ceil_top[sub])
        if self._any:
            np.minimum(d, self.over[sl], out=d)
        return d

    def override(self, mask, t, sl=(slice(None), slice(None))) -> None:
        self._dirty.append(sl)  # before the write: an exception after it still leaves the box listed
        self._any = True
        region = self.over[sl]
        np.minimum(region, t, out=region, where=mask)

    def full(self) -> np.ndarray:
        return self.region((slice(None), slice(None))).astype(np.float32)


class ActorPainter:
    """Pedestrians and furniture, far to near, over a frame's colour, semantic, shade and depth."""

    def _paint_actors(self, rgb, sem, scene: SceneDepth, shade, pose, obstacles, tw, hgt_bin, ids=None) -> None:
        """``ids``: None, or an (H, W) uint16 instance map that gets 1 + each actor's index in ``obstacles``
        (a sequence then) wherever the actor is drawn."""
        number = {id(ob): k for k, ob in enumerate(obstacles, 1)} if ids is not None else {}
        items = self._visible_actors(pose, obstacles, tw, hgt_bin)
        for (_, ob, px, py), sl in zip(items, self._actor_boxes(items)):
            if sl is not None:
                self._paint_actor(rgb, sem, scene, shade, pose, ob, px, py, sl, ids, number.get(id(ob), 0))

    def _visible_actors(self, pose, obstacles, tw, hgt_bin) -> list:
        """(distance, actor, robot-frame x, y) of the actors that can show, farthest first.

        Culled: behind the camera, beyond range, outside the field of view, or
        wholly behind walls taller than the actor on every bin it spans.
        """
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        fo = self.camera.forward_offset_m
        tan_lo, tan_hi = self.tan_lo, self.tan_hi
        items = []
        for ob in obstacles:
            ox, oy = ob.xy.tolist()  # Python floats: the same doubles, without numpy scalar overhead
            dx, dy = ox - x, oy - y
            px, py = c * dx + s * dy, -s * dx + c * dy  # robot frame
            qx = px - fo
            dist = math.hypot(qx, py)
            r = ob.radius
            if qx < -r or dist > MAX_RANGE_M:
                continue
            if qx > r:
                half = math.asin(min(1.0, r / dist))
                bearing = math.atan2(py, qx)
                lo = math.tan(max(bearing - half, -1.5))
                hi = math.tan(min(bearing + half, 1.5))
                if hi < tan_lo or lo > tan_hi:
                    continue
                b0 = int(min(max((lo - tan_lo) / (tan_hi - tan_lo) * (N_BINS - 1), 0), N_BINS - 1))
                b1 = int(min(max((hi - tan_lo) / (tan_hi - tan_lo) * (N_BINS - 1), 0), N_BINS - 1)) + 1
                if (tw[b0:b1] < dist - r).all() and (hgt_bin[b0:b1] >= ob.height).all():
                    continue
            items.append((dist, ob, np.float64(px), np.float64(py)))
        items.sort(key=lambda it: -it[0])
        return items

    def _actor_boxes(self, items) -> list:
        """Per item, the image rows and columns that can show its cylinder (None: none).

        The box holds the projection of the cylinder's bounding box plus a
        pixel; every pixel is decided by its own ray, so any box that holds
        the silhouette gives the same bytes.
        """
        cam = self.camera
        H, W = cam.height, cam.width
        if not items:
            return []
        r = np.array([[ob.radius] for _, ob, _, _ in items])
        px = np.array([[p] for _, _, p, _ in items])
        py = np.array([[q] for _, _, _, q in items])
        h = np.array([[ob.height] for _, ob, _, _ in items])
        sx = np.array([-1.0, 1.0, -1.0, 1.0] * 2)
        sy = np.array([-1.0, -1.0, 1.0, 1.0] * 2)
        up = np.array([0.0] * 4 + [1.0] * 4)
        u, v = cam.point_to_pixel(px + sx * r, py + sy * r, up * h)
        finite = np.isfinite(u).all(axis=1)
        u, v = np.where(np.isfinite(u), u, 0.0), np.where(np.isfinite(v), v, 0.0)  # rows not finite: whole frame
        u_lo, u_hi = np.floor(u.min(axis=1)), np.ceil(u.max(axis=1))
        v_lo, v_hi = np.floor(v.min(axis=1)), np.ceil(v.max(axis=1))
        boxes = []
        for k, (dist, ob, _, _) in enumerate(items):
            if not finite[k] or dist < ob.radius + 0.3:
                boxes.append((slice(0, H), slice(0, W)))
                continue
            u0, u1 = max(0, int(u_lo[k]) - 1), min(W, int(u_hi[k]) + 2)
            v0, v1 = max(0, int(v_lo[k]) - 1), min(H, int(v_hi[k]) + 2)
            boxes.append((slice(v0, v1), slice(u0, u1)) if u0 < u1 and v0 < v1 else None)
        return boxes

    def _paint_actor(self, rgb, sem, scene: SceneDepth, shade, pose, ob, px, py, sl, ids=None, ident=0) -> None:
        import cv2

        th = pose[2]
        fo = self.camera.forward_offset_m
        r = ob.radius
        ux, uy, k = self.ux[sl], self.uy[sl], self.slope[sl]
        qx, qy = np.float32(px - fo), np.float32(py)
        along = qx * ux + qy * uy
        perp = qx * uy - qy * ux  # signed distance of the axis from the ray
        inside = np.abs(perp) < r
        t = along - np.sqrt(np.maximum(np.float32(r * r) - perp * perp, 0.0))
        t = np.maximum(t, np.float32(0.01))
        zz = np.float32(self.h) + k * t
        hit = inside & (along > 0) & (zz >= 0) & (zz <= ob.height) & (t < scene.region(sl))
        bx, by, bw, bh = cv2.boundingRect(hit.view(np.uint8))
        if bw == 0:
            return
        # What follows only concerns hit pixels: crop to their box.
        crop = slice(by, by + bh), slice(bx, bx + bw)
        sl = tuple(slice(outer.start + inner.start, outer.start + inner.stop) for outer, inner in zip(sl, crop))
        hit, perp, t, zz, ux, uy = hit[crop], perp[crop], t[crop], zz[crop], ux[crop], uy[crop]
        rel = np.abs(perp) / np.float32(r)
        kind = getattr(ob, "kind", "person")
        region_shade = shade[sl]
        region_sem = sem[sl]
        under = None
        if kind == "person":
            hz = zz / np.float32(ob.height)
            head = hz > 0.87
            neck = (hz > 0.82) & ~head
            legs = hz < 0.48
            gap = legs & (hz > 0.04) & (rel < 0.14)
            mask = hit & ~((head & (rel > 0.45)) | (neck & (rel > 0.3)) | gap | (legs & (rel > 0.85)))
            # Later parts win: hair over skin over shoes over trousers over shirt.
            part = np.select([hz > 0.95, neck | head, hz < 0.04, legs], [4, 3, 2, 1], 0).astype(np.uint8)
            palette = np.array([ob.shirt, ob.trousers, _SHOES, ob.skin, ob.hair], np.uint8)
            colour = palette[part]
            sem_class = SEM_PERSON
        else:
            colour = np.empty(zz.shape + (3,), np.uint8)
            colour[:] = ob.colour
            sem_class = SEM_OBJECT
            if kind == "table":
                top = zz > ob.height - 0.05
                stem = rel < 0.12
                mask = hit & (top | stem)
                under = hit & ~mask
                np.copyto(colour, _TABLE_STEM, where=(stem & ~top)[..., None])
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
            if under is not None and under.any():
                np.multiply(region_shade, 0.45, out=region_shade, where=under)  # shade under furniture
                np.copyto(region_sem, SEM_OBJECT, where=under)  # not driveable either
                if ids is not None:
                    np.copyto(ids[sl], np.uint16(ident), where=under)
                scene.override(under, t, sl)
        cyl = np.float32(0.65) + np.float32(0.35) * np.sqrt(np.clip(1 - rel * rel, 0, 1))
        np.copyto(rgb[sl], colour, where=mask[..., None])
        np.copyto(region_shade, cyl, where=mask)
        np.copyto(region_sem, sem_class, where=mask)
        if ids is not None:
            np.copyto(ids[sl], np.uint16(ident), where=mask)
        scene.override(mask, t, sl)
