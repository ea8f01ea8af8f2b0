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


def _poly_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (n, 2) to polyline ``poly`` (k, 2)."""
    a = poly[:-1][None]
    d = (poly[1:] - poly[:-1])[None]
    p = points[:, None]
    t = np.clip(np.sum((p - a) * d, -1) / np.maximum(np.sum(d * d, -1), 1e-12), 0, 1)
    q = a + t[..., None] * d
    return np.min(np.linalg.norm(p - q, axis=-1), axis=1)


class World:
    """Static geometry, materials and appearance of one map + seed. Build with ``from_map``."""

    def __init__(self) -> None:  # use from_map
        self.map: Map
        self.seed: int

    @classmethod
    def from_map(cls, m: Map, seed: int = 0) -> "World":
        """Build the world of map ``m``; the same (map, seed) gives the same world, byte for byte."""
        if not isinstance(m, Map):
            raise WorldError(f"World.from_map needs a hallnav.shared.mapfile.Map, got {type(m).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise WorldError(f"world seed must be a non-negative integer, got {seed!r}")
        with _single_thread():
            return _build(m, int(seed))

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
        s_all = cum + t * seg_len
        out = []
        for k in range(len(starts) - 1):
            j = starts[k] + int(np.argmin(dist[starts[k]:starts[k + 1]]))
            out.append((float(s_all[j]), float(lat[j])))
        return out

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
        """Uint8 raster (SHADOW_RES_M cells, world origin) of floor shadow 0..255 cast by walls and roofs, cached per 15/10 degrees."""
        key = (int(round(sun_az_deg / 15.0)) % 24, int(np.clip(round(sun_el_deg / 10.0), 1, 9)))
        cached = self._shadow_cache.get(key)
        if cached is None:
            with _single_thread():
                cached = _shadow(self, key[0] * 15.0, key[1] * 10.0)
            if len(self._shadow_cache) >= 256:  # 0.4 MB each on the default map
                self._shadow_cache.clear()
            self._shadow_cache[key] = cached
        return cached


# ---------------------------------------------------------------------------
# construction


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


def _build(m: Map, seed: int) -> World:
    import cv2

    w = World()
    w.map, w.seed = m, seed
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    w.static_obstacles = []
    ids = sorted(m.intersections)
    w._squares = (np.array(ids), np.array([m.intersections[i].xy for i in ids], float),
                  np.array([m.intersection_radius(i) for i in ids]))
    a, dv, seg_len, cum, starts = [], [], [], [], [0]
    for index, h in enumerate(m.hallways):
        poly = m.directed[h.ids[0]].polyline
        d = np.diff(poly, axis=0)
        ln = np.hypot(d[:, 0], d[:, 1])
        a.append(poly[:-1]), dv.append(d), seg_len.append(ln), cum.append(np.concatenate([[0.0], np.cumsum(ln)[:-1]]))
        starts.append(starts[-1] + len(d))
    w._segs = (np.concatenate(a), np.concatenate(dv), np.concatenate(seg_len), np.concatenate(cum), starts)
    w._lengths = [m.directed[h.ids[0]].length for h in m.hallways]
    w._shadow_cache = {}

    # Appearance choices first, so geometry (verges) can depend on them.
    w.side_styles = {}
    w.floor_colours = {}
    w.joint_spacing = {}
    w.covered = {}
    for index, h in enumerate(m.hallways):
        w.floor_colours[index] = tx.floor_colour(rng)
        w.joint_spacing[index] = float(rng.uniform(1.0, 2.2))
        # At most one side has a grass verge, so the two directions of travel never mirror each other.
        verge_side = int(rng.choice([0, 1, -1]))
        for side in (+1, -1):
            verge = str(rng.choice(["grass", "rail"])) if side == verge_side else "none"
            if verge == "none":
                style = tx.random_style(rng, sign_text=f"{rng.integers(100, 999)}")
            else:
                style = tx.random_style(rng, material=str(rng.choice(["hedge", "hedge", "brick", "glass"])))
            w.side_styles[(index, side)] = SideStyle(verge, float(rng.uniform(1.0, 2.5)) if verge != "none" else 0.0,
                                                     style)
        w.covered[index] = bool(rng.random() < 0.35)
    w.intersection_styles = {}
    w.intersection_colours = {}
    for iid in sorted(m.intersections):
        w.intersection_colours[iid] = tx.floor_colour(rng)
        for facing in range(4):
            style = tx.random_style(rng, sign_text=f"{chr(65 + (iid - 1) % 26)}{facing + 1}")
            style.mural = int(rng.integers(3, 8))
            w.intersection_styles[(iid, facing)] = style

    # Raster extent.
    pts = np.concatenate([d.polyline for d in m.directed.values()])
    reach = max(h.width for h in m.hallways) / 2 + 2.5 + MARGIN_M
    lo = pts.min(axis=0) - reach
    hi = pts.max(axis=0) + reach
    cols, rows = (np.ceil((hi - lo) / RES_M).astype(int) + 1)
    if rows * cols > 40e6 or max(rows, cols) > 32000:  # memory, and cv2.remap's 32767-pixel limit
        raise WorldError(f"map {m.name!r} spans {hi[0]-lo[0]:.0f} x {hi[1]-lo[1]:.0f} m: too large for the "
                         f"{RES_M} m world raster (limit about 150 x 150 m, or 800 m long and thin)")
    w.origin = lo
    w.shape = (int(rows), int(cols))

    walk = np.zeros(w.shape, np.uint8)
    grass = np.zeros(w.shape, np.uint8)
    for index, h in enumerate(m.hallways):
        poly = m.directed[h.ids[0]].polyline
        _draw_band(walk, w, poly, -h.width / 2, h.width / 2, 1)
        for side in (+1, -1):
            st = w.side_styles[(index, side)]
            if st.verge != "none":
                a, b = sorted((side * h.width / 2, side * (h.width / 2 + st.verge_m)))
                _draw_band(grass, w, poly, a, b, 1)
    for iid, inter in m.intersections.items():
        r = m.intersection_radius(iid)
        _draw_rect(walk, w, inter.xy, r, 1)
    grass[walk > 0] = 0
    w.walkable = walk
    w.grass = grass
    open_ = (walk | grass).astype(np.uint8)
    w.dist_m = (cv2.distanceTransform(walk, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * RES_M - RES_M).astype(np.float32)

    w.walls = _wall_segments(w, open_, m)
    w.rails = _rail_segments(w, walk, grass)
    w.atlas = _paint_atlas(w)
    w.floor_rgb, w.floor_sem = _paint_floor(w, rng)
    w.ceiling_rgb, w.ceiling_mask = _paint_ceiling(w)
    return w


def _fill(img, w: World, poly_m: np.ndarray, value, res: float = RES_M) -> None:
    import cv2

    p = np.round(((np.asarray(poly_m, float) - w.origin) / res) * 16).astype(np.int32)
    cv2.fillConvexPoly(img, p, value, lineType=cv2.LINE_8, shift=4)


def _draw_band(img, w: World, poly: np.ndarray, lat_a: float, lat_b: float, value, res: float = RES_M) -> None:
    """Fill the band between lateral offsets a < b (metres, + = left) along a polyline."""
    normals = []
    for i in range(len(poly) - 1):
        d = poly[i + 1] - poly[i]
        d = d / np.linalg.norm(d)
        n = np.array([-d[1], d[0]])
        normals.append(n)
        a, b = poly[i], poly[i + 1]
        _fill(img, w, np.array([a + n * lat_a, b + n * lat_a, b + n * lat_b, a + n * lat_b]), value, res)
    for i in range(1, len(poly) - 1):  # wedges at bends: a triangle fan from the vertex on each edge
        v, n0, n1 = poly[i], normals[i - 1], normals[i]
        for lat in (lat_a, lat_b):
            _fill(img, w, np.array([v, v + n0 * lat, v + n1 * lat]), value, res)


def _draw_rect(img, w: World, centre, half: float, value, res: float = RES_M) -> None:
    cx, cy = centre
    _fill(img, w, np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                            [cx - half, cy + half]]), value, res)


def _owner(w: World, m: Map, q: np.ndarray, n: np.ndarray):
    """Which style a wall piece takes: the intersection square it borders, else the nearest hallway side."""
    for iid, inter in m.intersections.items():
        r = m.intersection_radius(iid) + 0.1
        if abs(q[0] - inter.xy[0]) <= r and abs(q[1] - inter.xy[1]) <= r:
            facing = int(np.round(math.atan2(n[1], n[0]) / (math.pi / 2))) % 4
            return ("int", iid, facing)
    best = None
    for index, h in enumerate(m.hallways):
        d = float(_poly_distance(q[None], m.directed[h.ids[0]].polyline)[0])
        if best is None or d < best[0]:
            best = (d, index)
    index = best[1]
    _, lat = m.directed[m.hallways[index].ids[0]].project(q)
    return ("hall", index, 1 if lat >= 0 else -1)


def _style_of(w: World, owner) -> tx.WallStyle:
    if owner[0] == "int":
        return w.intersection_styles[(owner[1], owner[2])]
    return w.side_styles[(owner[1], owner[2])].wall


def _wall_segments(w: World, open_: np.ndarray, m: Map) -> WallSegments:
    import cv2

    contours, _ = cv2.findContours(open_, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    p0s, p1s, ns, owners = [], [], [], []
    piece = 0.5
    for c in contours:
        if len(c) < 3:
            continue
        approx = cv2.approxPolyDP(c, 1.0, True).reshape(-1, 2).astype(float)
        if len(approx) < 2:
            continue
        for i in range(len(approx)):
            a_px, b_px = approx[i], approx[(i + 1) % len(approx)]
            a = a_px * RES_M + w.origin
            b = b_px * RES_M + w.origin
            e = b - a
            length = float(np.hypot(*e))
            if length < 1e-6:
                continue
            u = e / length
            n = np.array([-u[1], u[0]])
            mid_px = (a_px + b_px) / 2
            probe = np.rint(mid_px + n * 2.0).astype(int)
            inside = 0 <= probe[0] < open_.shape[1] and 0 <= probe[1] < open_.shape[0] and open_[probe[1], probe[0]]
            if not inside:
                n = -n
            k = max(1, int(math.ceil(length / piece)))
            run_start, run_owner = 0, None
            for j in range(k + 1):
                if j < k:
                    q = a + e * ((j + 0.5) / k) + n * 0.3
                    own = _owner(w, m, q, n)
                else:
                    own = None
                if j == 0:
                    run_owner = own
                    continue
                if own != run_owner or (j - run_start) * piece >= MAX_WALL_M:
                    p0s.append(a + e * (run_start / k))
                    p1s.append(a + e * (j / k))
                    ns.append(n)
                    owners.append(run_owner)
                    run_start, run_owner = j, own
    if not p0s:
        raise WorldError(f"map {m.name!r}: no walls found around the walkways")
    p0 = np.array(p0s)
    p1 = np.array(p1s)
    heights = np.array([_style_of(w, o).height_m for o in owners])
    return WallSegments(p0, p1, np.array(ns), heights, np.zeros(len(p0), int), np.zeros(len(p0), int), owners)


def _rail_segments(w: World, walk: np.ndarray, grass: np.ndarray) -> WallSegments:
    """Handrails along the walkway edge where a side is a 'rail' verge."""
    import cv2

    contours, _ = cv2.findContours(walk, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    p0s, p1s, ns = [], [], []
    m = w.map
    for c in contours:
        approx = cv2.approxPolyDP(c, 1.0, True).reshape(-1, 2).astype(float)
        for i in range(len(approx)):
            a_px, b_px = approx[i], approx[(i + 1) % len(approx)]
            a, b = a_px * RES_M + w.origin, b_px * RES_M + w.origin
            e = b - a
            length = float(np.hypot(*e))
            if length < 0.2:
                continue
            u = e / length
            n = np.array([-u[1], u[0]])
            k = max(1, int(math.ceil(length / 0.5)))
            flags = []
            for j in range(k):
                mid = a + e * ((j + 0.5) / k)
                ok = False
                nn = n
                for sgn in (1, -1):
                    out = np.rint(w.to_cell(mid - sgn * n * 0.1)).astype(int)
                    inn = np.rint(w.to_cell(mid + sgn * n * 0.1)).astype(int)
                    if (0 <= out[0] < grass.shape[1] and 0 <= out[1] < grass.shape[0] and grass[out[1], out[0]]
                            and walk[inn[1], inn[0]]):
                        own = _owner(w, m, mid + sgn * n * 0.3, sgn * n)
                        ok = own[0] == "hall" and w.side_styles[(own[1], own[2])].verge == "rail"
                        nn = sgn * n
                flags.append(nn if ok else None)
            j = 0
            while j < k:  # merge runs of railed pieces into one segment
                if flags[j] is None:
                    j += 1
                    continue
                j1 = j
                while j1 + 1 < k and flags[j1 + 1] is not None:
                    j1 += 1
                p0s.append(a + e * (j / k))
                p1s.append(a + e * ((j1 + 1) / k))
                ns.append(flags[j])
                j = j1 + 1
    if not p0s:
        empty = np.zeros((0, 2))
        return WallSegments(empty, empty, empty, np.zeros(0), np.zeros(0, int), np.zeros(0, int), [])
    n_ = len(p0s)
    return WallSegments(np.array(p0s), np.array(p1s), np.array(ns), np.full(n_, 0.95), np.zeros(n_, int),
                        np.zeros(n_, int), [("rail",)] * n_)


def _paint_atlas(w: World) -> np.ndarray:
    """Pack every wall segment's texture into tiles of ATLAS_TILE columns (cv2.remap's limit is 32767)."""
    segs = w.walls
    lengths = segs.length
    tile, x = 0, 0
    for i, length in enumerate(lengths):
        cols = int(np.ceil(length / tx.TEXEL_M)) + 1
        if x + cols + 4 > ATLAS_TILE:
            tile, x = tile + 1, 0
        segs.atlas_x[i] = x + 2
        segs.atlas_y[i] = tile * tx.WALL_ROWS
        x += cols + 4
    atlas = np.zeros(((tile + 1) * tx.WALL_ROWS, ATLAS_TILE, 3), np.uint8)
    for i, length in enumerate(lengths):
        style = _style_of(w, segs.owner[i])
        tex = tx.paint_wall(_offset_style(style, segs, i), float(length))
        x0, y0 = segs.atlas_x[i], segs.atlas_y[i]
        atlas[y0:y0 + tx.WALL_ROWS, x0:x0 + tex.shape[1]] = tex
        atlas[y0:y0 + tx.WALL_ROWS, x0 - 2:x0] = tex[:, :1]
        end = min(ATLAS_TILE, x0 + tex.shape[1] + 2)
        atlas[y0:y0 + tx.WALL_ROWS, x0 + tex.shape[1]:end] = tex[:, -1:]
    # Stored transposed (row = position along the wall): a rendered wall column walks along
    # one atlas row, which keeps cv2.remap in cache.
    return np.ascontiguousarray(atlas.transpose(1, 0, 2))


def _offset_style(style: tx.WallStyle, segs: WallSegments, i: int) -> tx.WallStyle:
    """Same style, but the door/window rhythm continues from the segment's position in the world."""
    from dataclasses import replace

    p0 = segs.p0[i]
    return replace(style, seed=style.seed + i, door_phase_m=style.door_phase_m + float(p0[0] * 0.37 + p0[1] * 0.61))


def _paint_floor(w: World, rng: np.random.Generator):
    import cv2

    m = w.map
    rows, cols = w.shape
    rgb = np.zeros((rows, cols, 3), np.uint8)
    rgb[:] = (55, 55, 58)
    grass_tile = tx.speckle_tile(rng, 256, 1.0)
    g = tx.tile_to(grass_tile, (rows, cols))
    gmask = w.grass > 0
    grass_col = np.stack([60 + 18 * g, 115 + 30 * g, 45 + 12 * g], -1)
    rgb[gmask] = np.clip(grass_col[gmask], 0, 255).astype(np.uint8)
    del grass_col

    walk_rgb = np.zeros_like(rgb)
    for index, h in enumerate(m.hallways):
        _draw_band(walk_rgb, w, m.directed[h.ids[0]].polyline, -h.width / 2, h.width / 2,
                   tuple(int(c) for c in w.floor_colours[index]))
    joint = np.zeros((rows, cols), np.uint8)
    for index, h in enumerate(m.hallways):
        d = m.directed[h.ids[0]]
        r0, r1 = m.intersection_radius(h.start), m.intersection_radius(h.end)
        spacing = w.joint_spacing[index]
        for s in np.arange(r0 + spacing, d.length - r1 - 0.3, spacing):
            _cross_line(joint, w, d, s, h.width, 1, 1)
        if index % 2 == 0:  # longitudinal centre joint on some hallways
            ss = np.linspace(r0, d.length - r1, max(2, int((d.length - r0 - r1) / 0.5)))
            pts = np.array([d.point_at(s) for s in ss])
            cv2.polylines(joint, [np.round((pts - w.origin) / RES_M * 16).astype(np.int32)], False, 1, 1,
                          cv2.LINE_8, 4)
    for iid, inter in m.intersections.items():
        r = m.intersection_radius(iid)
        _draw_rect(walk_rgb, w, inter.xy, r, tuple(int(c) for c in w.intersection_colours[iid]))
        step = 0.5 + 0.25 * (iid % 3)
        for k in np.arange(-r + step, r, step):
            for a, b in (([inter.xy[0] + k, inter.xy[1] - r], [inter.xy[0] + k, inter.xy[1] + r]),
                         ([inter.xy[0] - r, inter.xy[1] + k], [inter.xy[0] + r, inter.xy[1] + k])):
                pa = np.round((np.array(a) - w.origin) / RES_M * 16).astype(np.int32)
                pb = np.round((np.array(b) - w.origin) / RES_M * 16).astype(np.int32)
                cv2.line(joint, tuple(int(v) for v in pa), tuple(int(v) for v in pb), 1, 1, cv2.LINE_8, 4)
    marker = np.zeros((rows, cols), np.uint8)
    for hid, d in m.directed.items():  # paper A's intersection markers: a dividing line at the square edge
        _cross_line(marker, w, d, w.marker_s(hid), d.width, 1, 2)
    wmask = w.walkable > 0
    speck = tx.tile_to(tx.speckle_tile(rng, 256, 6.0), (rows, cols))
    base = walk_rgb.astype(np.float32) + speck[..., None]
    del speck
    base[joint > 0] *= 0.72
    base[marker > 0] *= 0.5
    edge = wmask & ~(cv2.erode(w.walkable, np.ones((5, 5), np.uint8)) > 0)
    base[edge] *= 0.85
    rgb[wmask] = np.clip(base[wmask], 0, 255).astype(np.uint8)
    sem = np.full((rows, cols), SEM_WALL, np.uint8)
    sem[gmask] = SEM_GRASS
    sem[wmask] = SEM_FLOOR
    return rgb, sem


def _cross_line(img, w: World, d, s: float, width: float, value, thickness: int) -> None:
    import cv2

    p = d.point_at(s)
    h = d.heading_at(s)
    n = np.array([-math.sin(h), math.cos(h)])
    a = np.round((p - n * width / 2 - w.origin) / RES_M * 16).astype(np.int32)
    b = np.round((p + n * width / 2 - w.origin) / RES_M * 16).astype(np.int32)
    cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), value, thickness, cv2.LINE_8, 4)


def _paint_ceiling(w: World):
    """Soffits over covered walkways, with beams and lights; CEIL_RES_M cells, same origin."""
    m = w.map
    shape = (int(np.ceil(w.shape[0] * RES_M / CEIL_RES_M)) + 1, int(np.ceil(w.shape[1] * RES_M / CEIL_RES_M)) + 1)
    rgb = np.zeros(shape + (3,), np.uint8)
    mask = np.zeros(shape, np.uint8)
    for index, h in enumerate(m.hallways):
        if not w.covered[index]:
            continue
        d = m.directed[h.ids[0]]
        tone = 150 + (index * 37) % 70
        colour = (tone, tone - 5, tone - 15)
        _draw_band(rgb, w, d.polyline, -h.width / 2 - 0.5, h.width / 2 + 0.5, colour, CEIL_RES_M)
        _draw_band(mask, w, d.polyline, -h.width / 2 - 0.5, h.width / 2 + 0.5, 1, CEIL_RES_M)
        for s in np.arange(1.0, d.length, 2.0):
            p, hd = d.point_at(s), d.heading_at(s)
            u = np.array([math.cos(hd), math.sin(hd)])
            n = np.array([-u[1], u[0]])
            beam = [p - n * (h.width / 2 + 0.5) - u * 0.1, p + n * (h.width / 2 + 0.5) - u * 0.1,
                    p + n * (h.width / 2 + 0.5) + u * 0.1, p - n * (h.width / 2 + 0.5) + u * 0.1]
            _fill(rgb, w, np.array(beam), (tone - 60, tone - 60, tone - 55), CEIL_RES_M)
            if int(s) % 4 == 1:
                lamp = [p - n * 0.3 + u * 0.5, p + n * 0.3 + u * 0.5, p + n * 0.3 + u * 0.8, p - n * 0.3 + u * 0.8]
                _fill(rgb, w, np.array(lamp), (255, 250, 235), CEIL_RES_M)
    for iid, inter in m.intersections.items():
        _draw_rect(mask, w, inter.xy, m.intersection_radius(iid), 0, CEIL_RES_M)
    return rgb, mask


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
