"""Random campus maps for the simulator: ``hallnav map generate``.

Writes a map file (the YAML of README's "Map format") of a random campus:
intersections on a jittered grid, joined by a random spanning tree plus a few
extra hallways that close loops, so some intersections are dead ends and some
routes have a choice. Hallways are 1.8..3.6 m wide (about two in five 3.0 m
or more, the ones the simulator puts tables and chairs in), about 8..30 m long,
straight or curved (``via`` points offset sideways from the chord: one bulge
or an S). Some hallways run diagonally across a grid cell, so angles at the
intersections are not all 90 degrees, and some junctions have two exits within
45 degrees of straight ahead (``hallnav map check`` lists those). A few places
are named. Every layout is verified before it is written: no hallway crosses
itself or another one, hallways that share no intersection keep their widths
plus 1 m apart, and no hallway runs through an intersection it does not end
at; a layout that fails is drawn again. The same seed and options give the
same bytes.

Usage:
    hallnav map generate --seed 7                      # YAML to stdout
    hallnav map generate --seed 7 -o campus7.yaml      # about 10-20 hallways
    hallnav map generate --seed 7 --hallways 24 -o big.yaml
    hallnav map check campus7.yaml && hallnav map render campus7.yaml -o campus7.png

Exit codes: 0 written; 2 a bad option.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

from hallnav.shared.contract import MAX_HALLWAY_ID

MIN_HALLWAYS = 2
MAX_HALLWAYS = MAX_HALLWAY_ID // 2  # two directed IDs per physical hallway
WIDE_M = 3.0  # the simulator furnishes hallways at least this wide
SIDE_GAP_M = 1.0  # between hallways that share no intersection, beyond their half-widths
JOIN_CLEAR_M = 6.0  # hallways meeting at an intersection may come close within this of its square
MIN_ANGLE_DEG = 50.0  # between any two hallways leaving one intersection
MIN_LENGTH_M, MAX_LENGTH_M = 8.0, 31.0

PLACE_NAMES = ("library", "cafe", "lab", "lecture-hall", "plaza", "entrance", "gym", "canteen", "reception",
               "workshop", "mail-room", "bike-shed", "auditorium", "studio", "archive", "clinic")

Point = tuple[float, float]


class MapGenError(ValueError):
    """Bad generator options (one line naming the option)."""


@dataclass
class _Layout:
    nodes: dict[int, Point]  # grid node index -> position
    edges: list[tuple[int, int]]
    widths: list[float] = field(default_factory=list)
    vias: list[list[Point]] = field(default_factory=list)


def generate_map(seed: int, hallways: int | None = None) -> dict:
    """A random campus map as the plain data ``parse_map`` reads (same seed, same map)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise MapGenError(f"--seed must be a non-negative integer, got {seed!r}")
    if hallways is not None and (isinstance(hallways, bool) or not isinstance(hallways, int)
                                 or not MIN_HALLWAYS <= hallways <= MAX_HALLWAYS):
        raise MapGenError(f"--hallways must be an integer {MIN_HALLWAYS}..{MAX_HALLWAYS} "
                          f"(two directed IDs each, at most {MAX_HALLWAY_ID}), got {hallways!r}")
    rng = random.Random(seed)  # Python's generator: the same stream on every platform and version
    n = hallways if hallways is not None else rng.randint(10, 20)
    for _ in range(500):
        layout = _draw_layout(rng, n)
        if layout is not None:
            return _to_map(rng, layout, seed)
    raise MapGenError(f"no valid layout of {n} hallways found for seed {seed}; try another seed")


def generate_yaml(seed: int, hallways: int | None = None) -> str:
    """The map file text of ``generate_map``."""
    option = f" --hallways {hallways}" if hallways is not None else ""
    return map_yaml(generate_map(seed, hallways), f"A random campus: hallnav map generate --seed {seed}{option}")


def map_yaml(data: dict, title: str) -> str:
    """Map data as a map file: flow style, one entry a line, like deploy/maps/; ``title`` heads it."""
    lines = [f"# {title}",
             f"# {len(data['intersections'])} intersections, {len(data['hallways'])} hallways. "
             "Coordinates in metres, x east, y north.",
             f"map: {data['map']}", "intersections:"]
    lines += [f"  - {{id: {i['id']}, xy: {_xy(i['xy'])}}}" for i in data["intersections"]]
    lines.append("hallways:")
    for h in data["hallways"]:
        via = f", via: [{', '.join(_xy(p) for p in h['via'])}]" if h.get("via") else ""
        lines.append(f"  - {{ids: [{h['ids'][0]}, {h['ids'][1]}], from: {h['from']}, to: {h['to']}, "
                     f"width: {h['width']:.1f}{via}}}")
    lines.append("places:")
    lines += [f"  - {{name: {p['name']}, hallway: {p['hallway']}, at: {p['at']:.2f}}}" for p in data["places"]]
    return "\n".join(lines) + "\n"


def _xy(p: Sequence[float]) -> str:
    return f"[{p[0]:.1f}, {p[1]:.1f}]"


# -- layout ----------------------------------------------------------------------


def _draw_layout(rng: random.Random, n: int) -> _Layout | None:
    """One try: grid, tree, loops, widths, curves; None when the checks reject it."""
    loops = 0 if n < 3 else rng.randint(1, max(1, n // 4))
    k = n + 1 - loops  # intersections
    cols = max(2, math.ceil(math.sqrt(k * 1.4)))
    rows = max(2, math.ceil(k * 1.4 / cols))
    xs, ys = [0.0], [0.0]
    for _ in range(cols - 1):
        xs.append(xs[-1] + rng.uniform(11.0, 17.0))
    for _ in range(rows - 1):
        ys.append(ys[-1] + rng.uniform(11.0, 17.0))
    grid = {c + r * cols: (round(xs[c] + rng.uniform(-1.5, 1.5), 1), round(ys[r] + rng.uniform(-1.5, 1.5), 1))
            for r in range(rows) for c in range(cols)}

    def neighbours(a: int) -> list[int]:
        c, r = a % cols, a // cols
        out = []
        for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
            if 0 <= c + dc < cols and 0 <= r + dr < rows:
                out.append(a + dc + dr * cols)
        return out

    def diagonal(a: int, b: int) -> bool:
        return a % cols != b % cols and a // cols != b // cols

    def crossing_diagonal(a: int, b: int) -> tuple[int, int]:
        """The other diagonal of the grid cell that diagonal a-b crosses."""
        ca, ra, cb, rb = a % cols, a // cols, b % cols, b // cols
        return (cb + ra * cols, ca + rb * cols)

    used: set[frozenset[int]] = set()
    degree: dict[int, int] = {}

    def can_add(a: int, b: int) -> bool:
        if frozenset((a, b)) in used or degree.get(a, 0) >= 4 or degree.get(b, 0) >= 4:
            return False
        if diagonal(a, b) and frozenset(crossing_diagonal(a, b)) in used:
            return False
        return all(_angle_ok(grid, a, b, o) for o in _linked(used, a)) and \
            all(_angle_ok(grid, b, a, o) for o in _linked(used, b))

    def add(a: int, b: int) -> None:
        used.add(frozenset((a, b)))
        edges.append((a, b))
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1

    edges: list[tuple[int, int]] = []
    start = rng.randrange(cols * rows)
    tree = {start}
    while len(tree) < k:  # random Prim: grow the tree by a random edge to a new node
        options = [(a, b) for a in sorted(tree) for b in neighbours(a) if b not in tree and can_add(a, b)
                   and (not diagonal(a, b) or rng.random() < 0.35)]
        if not options:
            return None
        a, b = rng.choice(options)
        add(a, b)
        tree.add(b)
    leaves = sorted(a for a in tree if degree[a] == 1)
    keep = set(rng.sample(leaves, min(len(leaves), n // 6)))
    while len(edges) < n:  # close loops, leaving some dead ends alone
        options = [(a, b) for a in sorted(tree) for b in neighbours(a) if a < b and b in tree
                   and a not in keep and b not in keep and can_add(a, b)]
        if not options:
            return None
        add(*rng.choice(options))
    layout = _Layout({a: grid[a] for a in sorted(tree)}, edges)
    layout.widths = [round(rng.uniform(WIDE_M, 3.6) if rng.random() < 0.4 else rng.uniform(1.8, 2.9), 1)
                     for _ in edges]
    wide_needed = max(2, n // 4) - sum(w >= WIDE_M for w in layout.widths)
    narrow = [i for i, w in enumerate(layout.widths) if w < WIDE_M]
    for i in rng.sample(narrow, max(0, min(wide_needed, len(narrow)))):
        layout.widths[i] = round(rng.uniform(WIDE_M, 3.6), 1)
    layout.vias = [[] for _ in edges]
    if not _valid(layout):
        return None
    order = list(range(len(edges)))
    rng.shuffle(order)
    curved = 0
    for i in order:
        if rng.random() >= 0.35 and (curved or i != order[-1]):
            continue
        for _ in range(10):  # resample a curve that comes too close to anything
            layout.vias[i] = _curve(rng, layout.nodes[edges[i][0]], layout.nodes[edges[i][1]])
            if _hallway_ok(layout, i):
                curved += 1
                break
        else:
            layout.vias[i] = []
    return layout if curved and _valid(layout) else None


def _linked(used: set[frozenset[int]], a: int) -> list[int]:
    return [next(iter(e - {a})) for e in used if a in e]


def _angle_ok(grid: dict[int, Point], at: int, b: int, other: int) -> bool:
    return _angle_between(_heading(grid[at], grid[b]), _heading(grid[at], grid[other])) >= MIN_ANGLE_DEG


def _curve(rng: random.Random, a: Point, b: Point) -> list[Point]:
    """Via points offset sideways from the chord a-b: one bulge or an S, rounded to 0.1 m."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dx, dy)
    nx, ny = -dy / length, dx / length
    if rng.random() < 0.6:
        amp = rng.choice((-1, 1)) * rng.uniform(0.12, 0.22) * length
        ts: Sequence[float] = (0.2, 0.4, 0.6, 0.8)

        def offset(t: float) -> float:
            return amp * math.sin(math.pi * t)
    else:
        amp = rng.choice((-1, 1)) * rng.uniform(0.07, 0.12) * length
        ts = (1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6)

        def offset(t: float) -> float:
            return amp * math.sin(2 * math.pi * t)
    return [(round(a[0] + t * dx + offset(t) * nx, 1), round(a[1] + t * dy + offset(t) * ny, 1)) for t in ts]


def _to_map(rng: random.Random, layout: _Layout, seed: int) -> dict:
    ids = {a: i + 1 for i, a in enumerate(sorted(layout.nodes))}  # row by row from the south-west, as the grid
    inters = [{"id": ids[a], "xy": list(layout.nodes[a])} for a in sorted(layout.nodes)]
    order = sorted(range(len(layout.edges)), key=lambda i: sorted((ids[layout.edges[i][0]], ids[layout.edges[i][1]])))
    halls = []
    for k, i in enumerate(order):
        a, b = layout.edges[i]
        via = layout.vias[i]
        if ids[a] > ids[b]:
            a, b, via = b, a, via[::-1]
        halls.append({"ids": [2 * k + 1, 2 * k + 2], "from": ids[a], "to": ids[b], "width": layout.widths[i],
                      **({"via": [list(p) for p in via]} if via else {})})
    names = rng.sample(PLACE_NAMES, rng.randint(2, 5))
    places = [{"name": name, "hallway": rng.randint(1, 2 * len(halls)), "at": round(rng.uniform(0.2, 0.8), 2)}
              for name in names]
    return {"map": f"campus-{seed}", "intersections": inters, "hallways": halls, "places": places}


# -- checks ----------------------------------------------------------------------


def _polyline(layout: _Layout, i: int) -> list[Point]:
    a, b = layout.edges[i]
    return [layout.nodes[a], *layout.vias[i], layout.nodes[b]]


def _radius(layout: _Layout, node: int) -> float:
    """The intersection square's half-size, as ``Map.intersection_radius``."""
    return max(w for (a, b), w in zip(layout.edges, layout.widths) if node in (a, b)) / 2


def _valid(layout: _Layout) -> bool:
    return all(_hallway_ok(layout, i) for i in range(len(layout.edges)))


def _hallway_ok(layout: _Layout, i: int) -> bool:
    """Hallway ``i`` against itself, every other hallway and every intersection it does not end at."""
    poly = _polyline(layout, i)
    width = layout.widths[i]
    length = sum(_dist(p, q) for p, q in zip(poly, poly[1:]))
    if not MIN_LENGTH_M <= length <= MAX_LENGTH_M or _self_crossing(poly):
        return False
    ends = set(layout.edges[i])
    for node, xy in layout.nodes.items():
        if node not in ends and _poly_dist(xy, poly) < _radius(layout, node) * math.sqrt(2) + width / 2 + 0.5:
            return False
    for j in range(len(layout.edges)):
        if j == i:
            continue
        other = _polyline(layout, j)
        shared = ends & set(layout.edges[j])
        need = (width + layout.widths[j]) / 2
        if not shared:
            if _polylines_cross(poly, other) or _min_dist(poly, other) < need + SIDE_GAP_M:
                return False
            continue
        node = next(iter(shared))
        here, there = _from_node(poly, layout.nodes[node]), _from_node(other, layout.nodes[node])
        if _angle_between(_heading(here[0], here[1]), _heading(there[0], there[1])) < MIN_ANGLE_DEG:
            return False
        if _polylines_cross(here, there, skip_first=True):
            return False
        clear = _radius(layout, node) + JOIN_CLEAR_M
        far = [p for p in _samples(here, 0.25) if _dist(p, layout.nodes[node]) > clear]
        if any(_poly_dist(p, there) < need + 0.2 for p in far):
            return False
    return True


def _from_node(poly: list[Point], node: Point) -> list[Point]:
    return poly if poly[0] == node else poly[::-1]


def _heading(a: Point, b: Point) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def _angle_between(h1: float, h2: float) -> float:
    return abs(math.degrees(math.atan2(math.sin(h1 - h2), math.cos(h1 - h2))))


def _dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _seg_point_dist(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    t = ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / max(dx * dx + dy * dy, 1e-12)
    t = min(1.0, max(0.0, t))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def _poly_dist(p: Point, poly: list[Point]) -> float:
    return min(_seg_point_dist(p, a, b) for a, b in zip(poly, poly[1:]))


def _orient(a: Point, b: Point, c: Point) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Whether segments a-b and c-d share a point (touching and collinear overlap included)."""
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if ((o1 > 0) != (o2 > 0)) and ((o3 > 0) != (o4 > 0)) and o1 and o2 and o3 and o4:
        return True
    eps = 1e-9
    return ((abs(o1) < eps and _seg_point_dist(c, a, b) < eps) or (abs(o2) < eps and _seg_point_dist(d, a, b) < eps)
            or (abs(o3) < eps and _seg_point_dist(a, c, d) < eps)
            or (abs(o4) < eps and _seg_point_dist(b, c, d) < eps))


def _seg_seg_dist(a: Point, b: Point, c: Point, d: Point) -> float:
    if segments_intersect(a, b, c, d):
        return 0.0
    return min(_seg_point_dist(a, c, d), _seg_point_dist(b, c, d), _seg_point_dist(c, a, b),
               _seg_point_dist(d, a, b))


def _min_dist(p: list[Point], q: list[Point]) -> float:
    return min(_seg_seg_dist(a, b, c, d) for a, b in zip(p, p[1:]) for c, d in zip(q, q[1:]))


def _polylines_cross(p: list[Point], q: list[Point], skip_first: bool = False) -> bool:
    """Whether two polylines share a point; ``skip_first``: they start at one point, ignore that one."""
    for i, (a, b) in enumerate(zip(p, p[1:])):
        for j, (c, d) in enumerate(zip(q, q[1:])):
            if skip_first and i == 0 and j == 0:
                continue  # the two first segments meet at the common start (their angle is checked)
            if segments_intersect(a, b, c, d):
                return True
    return False


def _self_crossing(poly: list[Point]) -> bool:
    segs = list(zip(poly, poly[1:]))
    return any(segments_intersect(*segs[i], *segs[j]) for i in range(len(segs)) for j in range(i + 2, len(segs)))


def _samples(poly: list[Point], step: float) -> list[Point]:
    out = []
    for a, b in zip(poly, poly[1:]):
        k = max(1, math.ceil(_dist(a, b) / step))
        out += [(a[0] + (b[0] - a[0]) * t / k, a[1] + (b[1] - a[1]) * t / k) for t in range(k)]
    return out + [poly[-1]]
