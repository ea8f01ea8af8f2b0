"""Draw a map as a topological map figure (paper A, Figure 2).

Intersections are numbered vertices, every physical hallway an edge drawn
along its polyline at its width, each directed hallway ID written beside the
edge on the side of its direction of travel (right-hand side, with a small
arrow), and named places as labelled diamonds. A map with an occupancy grid gets it as
the background: obstacles dark, unknown grey, free white.

``render_path`` draws a metric path on an occupancy grid in the style of paper
B's Fig. 8: obstacles, the area the robot's radius keeps it out of, the A*
path, start and goal markers, and a legend.
"""

from __future__ import annotations

import math

import numpy as np

from hallnav.shared.mapfile import Map
from hallnav.shared.occupancy import OCCUPIED, UNKNOWN, OccupancyGrid, path_length

_BG = (255, 255, 255)
_WALK = (222, 222, 222)
_EDGE = (90, 90, 90)
_VERTEX = (40, 90, 200)
_ID = (170, 40, 170)
_PLACE = (20, 140, 60)
_OBSTACLE = (45, 45, 45)
_UNKNOWN = (185, 185, 185)
_INFLATED = (170, 200, 250)  # BGR: a light orange
_PATH = (200, 80, 20)
_START = (40, 160, 40)
_GOAL = (30, 30, 210)


def _paint_grid(image: np.ndarray, grid: OccupancyGrid, origin_px: tuple[float, float], px_per_m: float,
                lethal: np.ndarray | None = None) -> None:
    """Colour the image's pixels by the grid cell under each (pixel ``origin_px`` is world (0, 0))."""
    height, width = image.shape[:2]
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    xy = np.stack([(u - origin_px[0]) / px_per_m, (origin_px[1] - v) / px_per_m], axis=-1)
    rc = grid.world_to_cell(xy)
    rows, cols = grid.shape
    inside = (rc[..., 0] >= 0) & (rc[..., 0] < rows) & (rc[..., 1] >= 0) & (rc[..., 1] < cols)
    cells = np.full((height, width), -2, np.int16)
    cells[inside] = grid.cells[rc[inside, 0], rc[inside, 1]]
    if lethal is not None:
        inflated = np.zeros((height, width), bool)
        inflated[inside] = lethal[rc[inside, 0], rc[inside, 1]]
        image[inflated] = _INFLATED
    image[cells == UNKNOWN] = _UNKNOWN
    image[cells == OCCUPIED] = _OBSTACLE


def render_map(m: Map, px_per_m: float = 14.0, margin_px: int = 90, closed: frozenset[int] = frozenset(),
               robots: dict[str, int] | None = None) -> np.ndarray:
    """The map as a BGR image; ``closed`` directed IDs are drawn red, ``robots`` maps name → hallway."""
    import cv2

    pts = np.concatenate([d.polyline for d in m.directed.values()])
    grid = m.occupancy
    if grid is not None:
        x0, y0, x1, y1 = grid.extent
        pts = np.vstack([pts, [[x0, y0], [x1, y1]]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    width = int((hi[0] - lo[0]) * px_per_m) + 2 * margin_px
    height = int((hi[1] - lo[1]) * px_per_m) + 2 * margin_px + 30
    image = np.full((height, width, 3), _BG, np.uint8)

    def to_px(xy) -> tuple[int, int]:
        x, y = xy
        return (int(round(margin_px + (x - lo[0]) * px_per_m)),
                int(round(height - 30 - margin_px - (y - lo[1]) * px_per_m)))

    font = cv2.FONT_HERSHEY_SIMPLEX
    if grid is not None:   # the floor is what the grid says: no hallway bands over it
        _paint_grid(image, grid, (margin_px - lo[0] * px_per_m, height - 30 - margin_px + lo[1] * px_per_m),
                    px_per_m)
    for h in m.hallways if grid is None else ():
        line = np.array([to_px(p) for p in m.directed[h.ids[0]].polyline], np.int32)
        cv2.polylines(image, [line], False, _WALK, max(2, int(h.width * px_per_m)), cv2.LINE_AA)
    for h in m.hallways:
        colour = (40, 40, 220) if h.ids[0] in closed or h.ids[1] in closed else _EDGE
        line = np.array([to_px(p) for p in m.directed[h.ids[0]].polyline], np.int32)
        cv2.polylines(image, [line], False, colour, 2, cv2.LINE_AA)
    for d in m.directed.values():
        s = d.length / 2.0
        mid = d.point_at(s)
        heading = d.heading_at(s)
        right = np.array([math.sin(heading), -math.cos(heading)])  # right-hand side of travel
        offset = (d.width / 2.0 + 1.4) * right
        label_xy = to_px(mid + offset)
        text = str(d.id)
        (tw, th), _ = cv2.getTextSize(text, font, 0.5, 1)
        cv2.putText(image, text, (label_xy[0] - tw // 2, label_xy[1] + th // 2), font, 0.5, _ID, 1, cv2.LINE_AA)
        tail = to_px(mid + (d.width / 2.0 + 0.4) * right - 1.0 * np.array([math.cos(heading), math.sin(heading)]))
        tip = to_px(mid + (d.width / 2.0 + 0.4) * right + 1.0 * np.array([math.cos(heading), math.sin(heading)]))
        cv2.arrowedLine(image, tail, tip, _ID, 1, cv2.LINE_AA, tipLength=0.4)
    for place in m.places.values():
        d = m.directed[place.hallway]
        xy = d.point_at(place.at * d.length)
        c = to_px(xy)
        diamond = np.array([(c[0], c[1] - 7), (c[0] + 7, c[1]), (c[0], c[1] + 7), (c[0] - 7, c[1])], np.int32)
        cv2.fillPoly(image, [diamond], _PLACE, cv2.LINE_AA)
        left = np.array([-math.sin(d.heading_at(place.at * d.length)), math.cos(d.heading_at(place.at * d.length))])
        t = to_px(xy + (d.width / 2.0 + 0.8) * left)
        cv2.putText(image, place.name, (t[0] - 20, t[1] + 4), font, 0.45, _PLACE, 1, cv2.LINE_AA)
    for i in m.intersections.values():
        c = to_px(i.xy)
        cv2.circle(image, c, 13, _VERTEX, -1, cv2.LINE_AA)
        text = str(i.id)
        (tw, th), _ = cv2.getTextSize(text, font, 0.5, 1)
        cv2.putText(image, text, (c[0] - tw // 2, c[1] + th // 2), font, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    for k, (name, hallway) in enumerate((robots or {}).items()):
        if hallway in m.directed:
            d = m.directed[hallway]
            c = to_px(d.point_at(d.length * 0.5))
            cv2.circle(image, c, 8, (0, 140, 255), -1, cv2.LINE_AA)
            cv2.putText(image, name, (c[0] + 9, c[1] - 9 - 12 * k), font, 0.45, (0, 100, 220), 1, cv2.LINE_AA)
    title = f"map {m.name}  ({len(m.hallways)} hallways, {len(m.directed)} directed IDs, hash {m.hash})"
    cv2.putText(image, title, (10, height - 12), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return image


def render_path(grid: OccupancyGrid, cost: np.ndarray, start_xy, goal_xy, path: np.ndarray | None,
                px_per_m: float = 20.0, margin_px: int = 20, title: str = "") -> np.ndarray:
    """A metric path on an occupancy grid as a BGR image, in paper B's Fig. 8 style.

    ``cost`` is the grid ``plan_path`` searched (``grid.inflate``): its lethal cells that are not
    obstacles are drawn as the inflated area. ``path`` None draws the start and goal only, and says so.
    """
    import cv2

    x0, y0, x1, y1 = grid.extent
    legend_h = 26
    width = int(round((x1 - x0) * px_per_m)) + 2 * margin_px
    height = int(round((y1 - y0) * px_per_m)) + 2 * margin_px + legend_h + 26
    image = np.full((height, width, 3), 255, np.uint8)
    top = margin_px + legend_h
    origin_px = (margin_px - x0 * px_per_m, top + y1 * px_per_m)

    def to_px(xy) -> tuple[int, int]:
        return (int(round(origin_px[0] + float(xy[0]) * px_per_m)), int(round(origin_px[1] - float(xy[1]) * px_per_m)))

    _paint_grid(image, grid, origin_px, px_per_m, lethal=~np.isfinite(cost))
    cv2.rectangle(image, to_px((x0, y1)), to_px((x1, y0)), (120, 120, 120), 1)
    if path is not None and len(path) > 1:
        line = np.array([to_px(p) for p in path], np.int32)
        cv2.polylines(image, [line], False, _PATH, 2, cv2.LINE_AA)
    cv2.circle(image, to_px(start_xy), 7, _START, -1, cv2.LINE_AA)
    g = to_px(goal_xy)
    cv2.drawMarker(image, g, _GOAL, cv2.MARKER_STAR, 16, 2, cv2.LINE_AA)

    font = cv2.FONT_HERSHEY_SIMPLEX
    x = margin_px
    for label, colour, kind in (("obstacle", _OBSTACLE, "box"), ("inflated", _INFLATED, "box"),
                                ("unknown", _UNKNOWN, "box"), ("A* path", _PATH, "line"),
                                ("start", _START, "dot"), ("goal", _GOAL, "star")):
        c = (x + 8, margin_px + 6)
        if kind == "box":
            cv2.rectangle(image, (c[0] - 7, c[1] - 7), (c[0] + 7, c[1] + 7), colour, -1)
            cv2.rectangle(image, (c[0] - 7, c[1] - 7), (c[0] + 7, c[1] + 7), (120, 120, 120), 1)
        elif kind == "line":
            cv2.line(image, (c[0] - 8, c[1]), (c[0] + 8, c[1]), colour, 2, cv2.LINE_AA)
        elif kind == "dot":
            cv2.circle(image, c, 6, colour, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(image, c, colour, cv2.MARKER_STAR, 14, 2, cv2.LINE_AA)
        cv2.putText(image, label, (x + 20, margin_px + 11), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        x += 34 + cv2.getTextSize(label, font, 0.45, 1)[0][0]
    what = (f"path {path_length(path):.1f} m, {len(path)} waypoints" if path is not None
            else "no path: the goal is unreachable or inside the inflated area")
    caption = f"{title}  {what}" if title else what
    size = min(0.45, 0.45 * (width - 2 * margin_px) / max(cv2.getTextSize(caption, font, 0.45, 1)[0][0], 1))
    cv2.putText(image, caption, (margin_px, height - 10), font, size, (0, 0, 0), 1, cv2.LINE_AA)
    return image
