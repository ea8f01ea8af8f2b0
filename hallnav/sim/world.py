"""The simulated world: walkways, walls, floors and ceilings built from a map file.

Geometry (any map, curves and overlaps included): the walkable area is the
union of every hallway corridor (its width along its polyline) and every
intersection square (half-size ``map.intersection_radius(i)``), rasterised at
``RES_M`` per cell. Some hallway sides have a grass verge (not driveable) in
front of their wall, some with a handrail at the walkway edge. The walls are
the boundary of walkway-plus-grass, traced with ``cv2.findContours`` and
simplified to straight segments (``approxPolyDP``, one cell tolerance), so the
renderer casts rays against a few hundred segments and the body collides
against the same raster.

Appearance is drawn per hallway side and per intersection face from the seed
(see textures.py): each wall segment owns a strip of one texture atlas.

Labels that depend only on the pose (hallway ID, arclength, intersection flag)
come from ``World.locate``; see its docstring for the exact rules.

This module holds the world as the simulator queries it (rasters, clearance,
labels, sun shadows) and the names of its constants; world_build.py builds it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from hallnav.shared.mapfile import Map
from hallnav.sim import textures as tx

RES_M = 0.025  # floor / collision raster cell
CEIL_RES_M = 0.05  # ceiling raster
SHADOW_RES_M = 0.1  # sun-shadow rasters (soft anyway)
CEILING_H_M = 3.0  # covered walkways: soffit height
MARGIN_M = 4.0
INTERSECTION_BUFFER_M = 0.40  # paper A §3.3: frames 40 cm before the marker and earlier are 0
MAX_HEADING_ERROR_DEG = 80.0  # beyond this the robot faces across the hallway: no hallway label
ATLAS_TILE = 8192
MAX_WALL_M = 50.0  # longer walls are split so each fits one atlas tile

# Semantic classes of the per-pixel buffer (Frame.semantic).
SEM_SKY = 0  # sky or ceiling
SEM_FLOOR = 1  # driveable walkway / intersection floor: the ONLY driveable class
SEM_GRASS = 2  # ground that is not driveable (grass, verge)
SEM_WALL = 3  # walls, hedges, handrails
SEM_PERSON = 4
SEM_OBJECT = 5  # tables, chairs, pillars
SEMANTIC_NAMES = {SEM_SKY: "sky", SEM_FLOOR: "floor", SEM_GRASS: "grass", SEM_WALL: "wall",
                  SEM_PERSON: "person", SEM_OBJECT: "object"}


class WorldError(ValueError):
    """The map cannot be turned into a world (one line naming why)."""


@dataclass
class PoseInfo:
    """Ground truth for a pose: what paper A's labeller would write down, or None where undefined."""

    hallway: int | None  # directed hallway ID; None in an intersection, off the walkways, or facing across
    s: float | None  # arclength (m) of the robot centre along that directed hallway
    lateral: float | None  # signed offset from the centreline, + = left of the direction of travel
    heading_error: float | None  # robot heading minus hallway heading (rad, wrapped)
    in_intersection: bool
    intersection_id: int | None  # the intersection square the robot centre is in
    intersection: int | None  # paper A flag: 1 past the marker, 0 >= 40 cm before it, None between/undefined
    marker_distance: float | None  # metres from the robot front to the marker line (negative: past it)
    physical: int | None = None  # index into map.hallways


@dataclass
class SideStyle:
    """One side of one physical hallway: what borders the walkway and the wall behind it."""

    verge: str  # "none" | "grass" | "rail" (grass with a handrail at the walkway edge)
    verge_m: float
    wall: tx.WallStyle


@dataclass
class WallSegments:
    """Vertical wall segments (world metres) and where each one's texture lives in the atlas."""

    p0: np.ndarray  # (n, 2)
    p1: np.ndarray  # (n, 2)
    normal: np.ndarray  # (n, 2) unit, pointing into the open area
    height: np.ndarray  # (n,)
    atlas_x: np.ndarray  # (n,) first atlas column
    atlas_y: np.ndarray  # (n,) atlas row of height WALL_TEX_H_M (top of this segment's tile)
    owner: list = field(default_factory=list)  # ("hall", index, side) | ("int", id, facing)

    @property
    def length(self) -> np.ndarray:
        return np.linalg.norm(self.p1 - self.p0, axis=1)

    def __len__(self) -> int:
        return len(self.p0)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class World:
    """Static geometry, materials and appearance of one map + seed. Build with ``from_map``."""

    def __init__(self) -> None:  # use from_map
        self.map: Map
        self.seed: int

    @classmethod
    def from_map(cls, m: Map, seed: int = 0) -> World:
        """Build the world of map ``m``; the same (map, seed) gives the same world, byte for byte."""
        if not isinstance(m, Map):
            raise WorldError(f"World.from_map needs a hallnav.shared.mapfile.Map, got {type(m).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise WorldError(f"world seed must be a non-negative integer, got {seed!r}")
        from hallnav.sim.world_build import build_world

        with _single_thread():
            return build_world(m, int(seed))

    # -- raster helpers ------------------------------------------------------

    def to_cell(self, xy) -> np.ndarray:
        """World metres -> (col, row) raster coordinates (cell centres at integers)."""
        xy = np.asarray(xy, dtype=float)
        return (xy - self.origin) / RES_M

    def _lookup(self, raster: np.ndarray, xy) -> np.ndarray:
        cr = np.rint(self.to_cell(xy)).astype(int)
        c = np.clip(cr[..., 0], 0, raster.shape[1] - 1)
        r = np.clip(cr[..., 1], 0, raster.shape[0] - 1)
        inside = (cr[..., 0] == c) & (cr[..., 1] == r)
        return np.where(inside, raster[r, c], 0)

    def clearance(self, xy) -> np.ndarray:
        """Distance (m) from points to the wall line / walkway edge (bilinear; <= 0 off the walkway)."""
        cr = self.to_cell(xy)
        c = np.clip(cr[..., 0], 0, self.shape[1] - 1.001)
        r = np.clip(cr[..., 1], 0, self.shape[0] - 1.001)
        c0, r0 = np.floor(c).astype(int), np.floor(r).astype(int)
        fc, fr = c - c0, r - r0
        d = self.dist_m
        val = ((d[r0, c0] * (1 - fc) + d[r0, c0 + 1] * fc) * (1 - fr)
               + (d[r0 + 1, c0] * (1 - fc) + d[r0 + 1, c0 + 1] * fc) * fr)
        inside = (cr[..., 0] == c) & (cr[..., 1] == r)
        return np.where(inside, val, -1.0)

    def is_walkable(self, xy) -> np.ndarray:
        return self._lookup(self.walkable, xy) > 0

    def is_free(self, xy, radius: float) -> bool:
        """True when a disc of ``radius`` at ``xy`` lies on walkway and touches no static obstacle."""
        if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius >= 0):
            raise ValueError(f"radius must be a non-negative number of metres, got {radius!r}")
        xy = np.asarray(xy, dtype=float).reshape(2)
        if not np.all(np.isfinite(xy)):
            raise ValueError(f"xy must be two finite numbers, got {xy.tolist()!r}")
        if float(self.clearance(xy)) < radius:
            return False
        for ob in self.static_obstacles:
            if math.hypot(xy[0] - ob.xy[0], xy[1] - ob.xy[1]) < radius + ob.radius:
                return False
        return True

    # -- labels --------------------------------------------------------------

    def intersection_at(self, xy) -> int | None:
        """The intersection whose square contains ``xy`` (nearest centre if several), else None."""
        ids, centres, radii = self._squares
        d = np.abs(centres - np.asarray(xy, float)[:2])
        inside = np.flatnonzero((d[:, 0] <= radii) & (d[:, 1] <= radii))
        if len(inside) == 0:
            return None
        return int(ids[inside[np.argmin(np.hypot(d[inside, 0], d[inside, 1]))]])

    def _project_all(self, xy):
        """(s, lateral) of ``xy`` on every physical hallway's forward polyline (as DirectedHallway.project)."""
        a, dv, seg_len, cum, starts = self._segs
        p = np.asarray(xy, float)[:2]
        rel = p - a
        t = np.clip(np.sum(rel * dv, 1) / np.maximum(seg_len**2, 1e-12), 0.0, 1.0)
        q = a + t[:, None] * dv
        dist = np.hypot(p[0] - q[:, 0], p[1] - q[:, 1])
        lat = (dv[:, 0] * rel[:, 1] - dv[:, 1] * rel[:, 0]) / np.maximum(seg_len, 1e-12)
        # Beyond a segment's end the offset from its line is not the distance to it: a hallway that goes
        # on straight past its end intersection would otherwise claim the next hallway's floor.
        lat = np.where((t > 0.0) & (t < 1.0), lat, np.copysign(dist, lat))
        s_all = cum + t * seg_len
        # Per hallway, its nearest segment (the first of equals, as argmin): one pass for all hallways.
        first = np.asarray(starts[:-1])
        nearest = np.flatnonzero(dist == np.repeat(np.minimum.reduceat(dist, first), np.diff(starts)))
        j = nearest[np.searchsorted(nearest, first)]
        return list(zip(s_all[j].tolist(), lat[j].tolist()))

    def marker_s(self, hallway_id: int) -> float:
        """Arclength of the intersection marker of a directed hallway: where it enters its end square."""
        d = self.map.directed[hallway_id]
        return d.length - self.map.intersection_radius(d.end)

    def locate(self, pose, front_m: float = 0.3) -> PoseInfo:
        """Ground-truth labels of a pose (x, y, theta), by construction.

        * Inside an intersection square (robot centre): hallway None, intersection 1.
        * On a corridor (|lateral| <= width/2 + 5 cm, nearest corridor wins): the
          directed hallway whose direction is within 90 degrees of the heading;
          if even that is more than MAX_HEADING_ERROR_DEG off, hallway None.
        * Intersection flag (paper A §3.3) from the robot *front* (``front_m``
          ahead of the centre, the body radius): 1 once the front reaches the
          marker line (``length - intersection_radius(end)``), 0 when it is 40 cm
          or more before it, None in between.
        * Off every walkway: all None.
        """
        x, y, th = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise ValueError(f"pose must be three finite numbers (x, y, theta), got {pose!r}")
        iid = self.intersection_at((x, y))
        if iid is not None:
            return PoseInfo(None, None, None, None, True, iid, 1, None)
        best = None
        for index, (s, lat) in enumerate(self._project_all((x, y))):
            h = self.map.hallways[index]
            if abs(lat) > h.width / 2 + 0.05 or s <= 0.0 or s >= self._lengths[index]:
                continue
            if best is None or abs(lat) < abs(best[2]):
                best = (index, s, lat)
        if best is None:
            return PoseInfo(None, None, None, None, False, None, None, None)
        index, s, lat = best
        h = self.map.hallways[index]
        fwd = self.map.directed[h.ids[0]]
        err = float(_wrap(th - fwd.heading_at(s)))
        hid = h.ids[0]
        if abs(err) > math.pi / 2:
            hid, s, lat, err = h.ids[1], fwd.length - s, -lat, float(_wrap(err - math.pi))
        if abs(err) > math.radians(MAX_HEADING_ERROR_DEG):
            return PoseInfo(None, s, lat, err, False, None, None, None, index)
        front = (x + front_m * math.cos(th), y + front_m * math.sin(th))
        s_front = self._project_all(front)[index][0]
        if hid != h.ids[0]:
            s_front = self._lengths[index] - s_front
        to_marker = self.marker_s(hid) - s_front
        if to_marker <= 0.0:
            flag = 1
        elif to_marker >= INTERSECTION_BUFFER_M:
            flag = 0
        else:
            flag = None
        return PoseInfo(hid, s, lat, err, False, None, flag, float(to_marker), index)

    def pose_at(self, hallway_id: int, fraction: float, lateral: float = 0.0, heading_offset: float = 0.0):
        """Pose (x, y, theta) at a fraction of a directed hallway, facing along it."""
        if hallway_id not in self.map.directed:
            raise WorldError(f"unknown hallway {hallway_id} (map {self.map.name!r} has {sorted(self.map.directed)})")
        if not (isinstance(fraction, (int, float)) and 0.0 <= fraction <= 1.0):
            raise WorldError(f"fraction along hallway {hallway_id} must be in 0..1, got {fraction!r}")
        d = self.map.directed[hallway_id]
        s = fraction * d.length
        p = d.point_at(s)
        h = d.heading_at(s)
        n = np.array([-math.sin(h), math.cos(h)])
        q = p + lateral * n
        return (float(q[0]), float(q[1]), float(_wrap(h + heading_offset)))

    # -- lighting support ----------------------------------------------------

    def shadow_raster(self, sun_az_deg: float, sun_el_deg: float) -> np.ndarray:
        """Uint8 raster (SHADOW_RES_M cells, world origin) of floor shadow 0..255 cast by walls and roofs,
        cached per 15/10 degrees."""
        key = (int(round(sun_az_deg / 15.0)) % 24, int(np.clip(round(sun_el_deg / 10.0), 1, 9)))
        cached = self._shadow_cache.get(key)
        if cached is None:
            with _single_thread():
                cached = _shadow(self, key[0] * 15.0, key[1] * 10.0)
            if len(self._shadow_cache) >= 256:  # 0.4 MB each on the default map
                self._shadow_cache.clear()
            self._shadow_cache[key] = cached
        return cached


@contextmanager
def _single_thread():
    """Run OpenCV single-threaded: some kernels (the precise distance transform) give
    thread-count-dependent floats, and a world must be the same in every process."""
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


def _shadow(w: World, az_deg: float, el_deg: float) -> np.ndarray:
    """Floor shadow: every cell from which the sun ray meets a wall (3.5 m) or roof within reach."""
    import cv2

    shape = (int(np.ceil(w.shape[0] * RES_M / SHADOW_RES_M)) + 1, int(np.ceil(w.shape[1] * RES_M / SHADOW_RES_M)) + 1)
    solid = 1 - cv2.resize((w.walkable | w.grass), (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    roof = cv2.resize(w.ceiling_mask, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    length_m = min(12.0, 3.5 / math.tan(math.radians(max(el_deg, 5.0))))
    n = max(2, int(length_m / SHADOW_RES_M))
    # Sun azimuth: compass degrees from north (+y), clockwise. Shadow falls away from the sun:
    # a cell is shaded if a solid cell lies toward the sun within `length_m`.
    sx, sy = math.sin(math.radians(az_deg)), math.cos(math.radians(az_deg))
    k = 2 * n + 1
    kernel = np.zeros((k, k), np.uint8)
    for t in range(n + 1):
        kernel[int(round(n + sy * t)), int(round(n + sx * t))] = 1
    occ = cv2.dilate(solid.astype(np.uint8), kernel, anchor=(n, n))
    shade = np.maximum(occ.astype(np.float32), roof.astype(np.float32) * 0.9)
    shade = cv2.GaussianBlur(shade, (5, 5), 0)
    return np.clip(shade * 255.0 + 0.5, 0, 255).astype(np.uint8)
