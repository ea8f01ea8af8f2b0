"""Building a ``World`` from a map: walkway rasters, walls, handrails, and their appearance.

``build_world`` turns a map and a seed into the rasters and segments of
world.py's ``World``: the appearance choices per hallway side and intersection
face (drawn first, so the verges can depend on them), the walkable and grass
rasters, the wall segments traced from their boundary, the handrails along
railed verges, and the painted texture atlas, floor and ceiling. The same
(map, seed) gives the same world, byte for byte (``World.from_map`` runs it
with OpenCV single-threaded).
"""

from __future__ import annotations

import math

import numpy as np

from hallnav.shared.mapfile import Map
from hallnav.sim import textures as tx
from hallnav.sim.world import (
    ATLAS_TILE,
    CEIL_RES_M,
    MARGIN_M,
    MAX_WALL_M,
    RES_M,
    SEM_FLOOR,
    SEM_GRASS,
    SEM_WALL,
    SideStyle,
    WallSegments,
    World,
    WorldError,
)


def _poly_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (n, 2) to polyline ``poly`` (k, 2)."""
    a = poly[:-1][None]
    d = (poly[1:] - poly[:-1])[None]
    p = points[:, None]
    t = np.clip(np.sum((p - a) * d, -1) / np.maximum(np.sum(d * d, -1), 1e-12), 0, 1)
    q = a + t[..., None] * d
    return np.min(np.linalg.norm(p - q, axis=-1), axis=1)


def build_world(m: Map, seed: int) -> World:
    """The world of map ``m`` and ``seed``; call it through ``World.from_map`` (single-threaded OpenCV)."""
    import cv2

    w = World()
    w.map, w.seed = m, seed
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    w.static_obstacles = []
    ids = sorted(m.intersections)
    w._squares = (np.array(ids), np.array([m.intersections[i].xy for i in ids], float),
                  np.array([m.intersection_radius(i) for i in ids]))
    a, dv, seg_len, cum, starts = [], [], [], [], [0]
    for _index, h in enumerate(m.hallways):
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
    for index, _h in enumerate(m.hallways):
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

