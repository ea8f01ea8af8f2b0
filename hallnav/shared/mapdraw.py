"""Draw a map as a topological map figure (paper A, Figure 2).

Intersections are numbered vertices, every physical hallway an edge drawn
along its polyline at its width, each directed hallway ID written beside the
edge on the side of its direction of travel (right-hand side, with a small
arrow), and named places as labelled diamonds.
"""

from __future__ import annotations

import math

import numpy as np

from hallnav.shared.mapfile import Map

_BG = (255, 255, 255)
_WALK = (222, 222, 222)
_EDGE = (90, 90, 90)
_VERTEX = (40, 90, 200)
_ID = (170, 40, 170)
_PLACE = (20, 140, 60)


def render_map(m: Map, px_per_m: float = 14.0, margin_px: int = 90, closed: frozenset[int] = frozenset(),
               robots: dict[str, int] | None = None) -> np.ndarray:
    """The map as a BGR image; ``closed`` directed IDs are drawn red, ``robots`` maps name → hallway."""
    import cv2

    pts = np.concatenate([d.polyline for d in m.directed.values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    width = int((hi[0] - lo[0]) * px_per_m) + 2 * margin_px
    height = int((hi[1] - lo[1]) * px_per_m) + 2 * margin_px + 30
    image = np.full((height, width, 3), _BG, np.uint8)

    def to_px(xy) -> tuple[int, int]:
        x, y = xy
        return (int(round(margin_px + (x - lo[0]) * px_per_m)),
                int(round(height - 30 - margin_px - (y - lo[1]) * px_per_m)))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for h in m.hallways:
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
