"""Drawing labels and predictions the way paper A's figures do.

Usage:
    from hallnav.sim.figures import draw_overlay, draw_birdseye
    img = draw_overlay(rgb, driveable, goal, hallway=12, intersection=0, conf=0.98)   # Fig. 3
    top = draw_birdseye(driveable, CameraModel(), goal=goal)                          # Fig. 5
    hallnav dataset show data/sim --index 3 --birdseye -o frame3.png

``draw_overlay``: the 64 driveable boundary points (slice centres, 10k + 4.5)
joined by a yellow line, the goal as a magenta dot, the hallway ID (with its
confidence when given) top right and the intersection flag in the middle, in
magenta. ``draw_birdseye``: the same boundary projected onto the floor with
the camera's ground homography, in the robot frame (x forward = up, y left =
left), with the robot, the camera's field of view, the free-space polygon and
range rings. The edge and the README reuse both for predictions (pass the
network's outputs instead of labels). ``draw_dense``: a frame's dense labels
(hallnav/shared/dataset_dense.py), the walkable mask as a green tint (or every
class in its ``CLASS_COLOURS`` colour) and each object's box with its class
and distance. Images are RGB uint8.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

YELLOW = (255, 230, 0)
MAGENTA = (255, 0, 255)
GREEN = (60, 200, 90)
GREY = (150, 150, 150)
DARK = (25, 25, 30)
WHITE = (240, 240, 240)
# One colour per class of contract.SEG_CLASSES, in its order; unlabelled pixels stay untinted.
CLASS_COLOURS = ((120, 170, 240), GREEN, (175, 160, 40), (150, 140, 170), (235, 60, 60), (245, 150, 30),
                 (40, 170, 245), (190, 90, 220), (250, 250, 250))
TINT_ALPHA = 0.4
CYAN = (0, 220, 255)


def boundary_pixels(driveable: Sequence[float], width: int = 640, height: int = 360) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) pixel-centre coordinates of the 64 boundary points: slice centres, top of the driveable run."""
    d = np.clip(np.asarray(driveable, float).reshape(-1), 0.0, 1.0)
    n = len(d)
    slice_w = width / n
    u = np.arange(n) * slice_w + (slice_w - 1) / 2.0
    v = height - d * height - 0.5
    return u, v


def _text(img: np.ndarray, text: str, org: tuple[int, int], colour=MAGENTA, scale: float = 0.7,
          thickness: int = 2) -> None:
    import cv2

    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, DARK, thickness + 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv2.LINE_AA)


def _text_size(text: str, scale: float = 0.7, thickness: int = 2) -> tuple[int, int]:
    import cv2

    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    return w, h


def draw_overlay(rgb: np.ndarray, driveable: Sequence[float] | None, goal: Sequence[float] | None,
                 hallway: int | None, intersection: float | int | None, conf: float | None = None) -> np.ndarray:
    """A copy of ``rgb`` with labels or predictions drawn on it (paper A, Fig. 3).

    ``goal`` is normalised (x/width, y/height); ``intersection`` is a label
    (0/1/None) or a probability; ``conf`` the hallway confidence, if any.
    """
    import cv2

    img = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"rgb must be an (h, w, 3) image, got shape {img.shape}")
    h, w = img.shape[:2]
    if driveable is not None:
        u, v = boundary_pixels(driveable, w, h)
        pts = np.round(np.stack([u, v], axis=1) * 16).astype(np.int32)
        cv2.polylines(img, [pts], False, YELLOW, 2, cv2.LINE_AA, shift=4)
        for p in pts:
            cv2.circle(img, (int(p[0]), int(p[1])), 2 * 16, YELLOW, -1, cv2.LINE_AA, shift=4)
    if goal is not None:
        gx, gy = float(goal[0]) * w, float(goal[1]) * h
        c = (int(round(gx * 16)), int(round(gy * 16)))
        cv2.circle(img, c, 8 * 16, DARK, -1, cv2.LINE_AA, shift=4)
        cv2.circle(img, c, 6 * 16, MAGENTA, -1, cv2.LINE_AA, shift=4)
    label = "hallway -" if hallway is None else f"hallway {int(hallway)}"
    if conf is not None:
        label += f" ({float(conf):.3f})"
    tw, th = _text_size(label)
    _text(img, label, (w - tw - 10, th + 12))
    if intersection is None:
        flag = "intersection: -"
    elif isinstance(intersection, (int, np.integer)) or float(intersection) in (0.0, 1.0):
        flag = f"intersection: {int(intersection)}"
    else:
        flag = f"intersection: {float(intersection):.2f}"
    tw, th = _text_size(flag)
    _text(img, flag, ((w - tw) // 2, h // 2 - 40))
    return img


def ground_boundary(driveable: Sequence[float], camera: Any, max_range_m: float = 12.0) -> np.ndarray:
    """(64, 2) floor points (x forward, y left, robot frame) of the boundary; far or sky points clamped.

    A boundary at or above the horizon (free as far as the camera sees) is put
    at ``max_range_m`` along that column's bearing.
    """
    u, v = boundary_pixels(driveable, camera.width, camera.height)
    x, y = camera.pixel_to_ground(u, v)
    # Bearing of each column from a ground point just below the horizon (always defined).
    v_ref = np.full_like(u, min(max(camera.horizon_row + 4.0, 0.0), camera.height - 1.0))
    bx, by = camera.pixel_to_ground(u, v_ref)
    bad = ~np.isfinite(x) | ~np.isfinite(y)
    x = np.where(bad, bx, x)
    y = np.where(bad, by, y)
    pts = np.stack([x, y], axis=1)
    rng = np.hypot(pts[:, 0], pts[:, 1])
    far = bad | (rng > max_range_m)
    scale = np.where(far, max_range_m / np.maximum(rng, 1e-9), 1.0)
    return pts * scale[:, None]


def draw_birdseye(driveable: Sequence[float] | None, camera: Any, goal: Sequence[float] | None = None,
                  size: int = 360, max_range_m: float = 8.0, ring_m: float = 2.0) -> np.ndarray:
    """Top view of the projected driveable boundary in the robot frame (paper A, Fig. 5)."""
    import cv2

    img = np.full((size, size, 3), DARK, np.uint8)
    margin = 24
    ppm = (size - 2 * margin) / max_range_m  # pixels per metre
    origin = np.array([size / 2.0, size - margin - 0.4 * ppm])

    def to_px(pts: np.ndarray) -> np.ndarray:  # robot (x fwd, y left) -> image (right, down)
        pts = np.asarray(pts, float).reshape(-1, 2)
        return np.round((np.stack([origin[0] - pts[:, 1] * ppm, origin[1] - pts[:, 0] * ppm], 1)) * 16
                        ).astype(np.int32)

    # Field of view: the rays of the bottom-row corners and the horizon, as far as the rings go.
    hw = math.radians(camera.hfov_deg) / 2
    cam = np.array([[camera.forward_offset_m, 0.0]])
    for sgn in (1, -1):
        far = cam + max_range_m * 1.5 * np.array([[math.cos(hw), sgn * math.sin(hw)]])
        cv2.line(img, tuple(to_px(cam)[0]), tuple(to_px(far)[0]), GREY, 1, cv2.LINE_AA, shift=4)
    c = (int(round(origin[0] * 16)), int(round(origin[1] * 16)))
    r = ring_m
    while r <= max_range_m * 1.42:
        cv2.circle(img, c, int(round(r * ppm * 16)), (70, 70, 80), 1, cv2.LINE_AA, shift=4)
        lx, ly = int(origin[0] + 4), int(origin[1] - r * ppm - 4)
        if ly > 12:
            _text(img, f"{r:g} m", (lx, ly), GREY, 0.4, 1)
        r += ring_m
    if driveable is not None:
        bound = ground_boundary(driveable, camera, max_range_m * 1.5)
        # Near edge of what the camera sees: the bottom image row, left to right.
        u_bottom = np.array([0.0, camera.width - 1.0])
        nx, ny = camera.pixel_to_ground(u_bottom, np.full(2, camera.height - 1.0))
        near = np.stack([nx, ny], 1)
        poly = np.concatenate([near[:1], bound, near[1:]])
        overlay = img.copy()
        cv2.fillPoly(overlay, [to_px(poly)], GREEN, cv2.LINE_AA, shift=4)
        img = cv2.addWeighted(overlay, 0.45, img, 0.55, 0)
        cv2.polylines(img, [to_px(bound)], False, YELLOW, 2, cv2.LINE_AA, shift=4)
        for p in to_px(bound):
            cv2.circle(img, (int(p[0]), int(p[1])), 2 * 16, YELLOW, -1, cv2.LINE_AA, shift=4)
    if goal is not None:
        # The goal is a vanishing point: only its bearing means something on the floor.
        gu = float(goal[0]) * camera.width
        v_ref = min(max(camera.horizon_row + 4.0, 0.0), camera.height - 1.0)
        gx, gy = camera.pixel_to_ground(gu, v_ref)
        bearing = math.atan2(float(gy), float(gx) - camera.forward_offset_m)
        tip = cam + max_range_m * np.array([[math.cos(bearing), math.sin(bearing)]])
        cv2.line(img, tuple(to_px(cam)[0]), tuple(to_px(tip)[0]), MAGENTA, 2, cv2.LINE_AA, shift=4)
    # The robot: a 0.6 m disc with its heading.
    cv2.circle(img, c, int(round(0.3 * ppm * 16)), WHITE, 2, cv2.LINE_AA, shift=4)
    tip = to_px(np.array([[0.45, 0.0]]))[0]
    cv2.line(img, c, (int(tip[0]), int(tip[1])), WHITE, 2, cv2.LINE_AA, shift=4)
    _text(img, "robot frame, x forward", (8, 18), GREY, 0.45, 1)
    return img


def prediction_fields(pred: dict) -> tuple[Any, Any, Any, Any, Any]:
    """(driveable 0..1, goal, hallway, intersection, conf) of a recorded prediction dict.

    Accepts the ``Prediction`` message's own convention for ``driveable``
    (64 values x 255) as well as fractions, ``hallway_conf`` or ``conf`` (what
    hallnav/edge/record.py writes); prefers ``hallway_filtered``.
    """
    d = pred.get("driveable")
    if d is not None:
        d = np.asarray(d, float)
        if d.size and d.max() > 1.0:
            d = d / 255.0
    hallway = pred.get("hallway_filtered") or pred.get("hallway")
    conf = pred.get("hallway_conf", pred.get("conf"))
    return d, pred.get("goal"), hallway, pred.get("intersection"), conf


def draw_dense(rgb: np.ndarray, classes: np.ndarray | None = None, objects: Sequence[dict] | None = None,
               all_classes: bool = False) -> np.ndarray:
    """A copy of ``rgb`` with a frame's dense labels: the walkable pixels of ``classes`` (a class map at the
    image's size) tinted green, or with ``all_classes`` every class tinted in its colour; each object's box,
    class, distance and ground-contact point."""
    import cv2

    from hallnav.shared.contract import OBJECT_CLASSES, SEG_CLASSES
    from hallnav.shared.dataset_dense import walkable_mask

    img = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    if classes is not None:
        classes = np.asarray(classes)
        if classes.shape != img.shape[:2]:
            raise ValueError(f"class map is {classes.shape}, the image {img.shape[:2]}")
        palette = np.zeros((256, 3), np.uint8)
        palette[: len(CLASS_COLOURS)] = CLASS_COLOURS
        tint = walkable_mask(classes) if not all_classes else classes < len(SEG_CLASSES)
        blend = cv2.addWeighted(palette[classes], TINT_ALPHA, img, 1.0 - TINT_ALPHA, 0.0)
        np.copyto(img, blend, where=tint[..., None])
    def colour_of(obj: dict) -> tuple[int, int, int]:
        return CLASS_COLOURS[SEG_CLASSES.index(obj["class"])] if obj["class"] in OBJECT_CLASSES else WHITE

    for obj in objects or ():
        x0, y0, x1, y1 = (int(v) for v in obj["box"])
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), DARK, 3)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour_of(obj), 1)
    for obj in objects or ():  # the names after all the boxes, so no box crosses one
        x0, y0, x1, y1 = (int(v) for v in obj["box"])
        colour = colour_of(obj)
        text = obj["class"] + (f" {obj['distance_m']:.1f} m" if obj.get("distance_m") is not None else "")
        tw, th = _text_size(text, 0.4, 1)
        ty = y0 - 3 if y0 >= th + 6 else y1 + th + 3  # above the box, or below it when that is off the image
        cv2.rectangle(img, (x0, ty - th - 3), (x0 + tw + 4, ty + 3), colour, -1)
        cv2.putText(img, text, (x0 + 2, ty), cv2.FONT_HERSHEY_SIMPLEX, 0.4, DARK, 1, cv2.LINE_AA)
        contact = obj.get("contact")
        if contact is not None and 0 <= contact[0] < img.shape[1] and 0 <= contact[1] < img.shape[0]:
            c = (int(round((contact[0] - 0.5) * 16)), int(round((contact[1] - 0.5) * 16)))
            cv2.circle(img, c, 4 * 16, DARK, -1, cv2.LINE_AA, shift=4)
            cv2.circle(img, c, 3 * 16, colour, -1, cv2.LINE_AA, shift=4)
    return img


def _floor_line(camera: Any, a: np.ndarray, b: np.ndarray, n: int = 48) -> np.ndarray:
    """Pixel points (x16, int32) of the floor segment a..b (robot frame, m) that the camera sees."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = a[None] + t * (b - a)[None]
    u, v = camera.ground_to_pixel(pts[:, 0], pts[:, 1])
    u, v = np.asarray(u, float), np.asarray(v, float)
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u <= camera.width - 1) & (v >= 0) & (v <= camera.height - 1)
    return np.round(np.stack([u[ok], v[ok]], axis=1) * 16).astype(np.int32)


def _end_bar(img: np.ndarray, camera: Any, end: np.ndarray, half: np.ndarray, colour) -> None:
    """A bar across a step ray at its end (floor point ``end``), ``half`` either side, drawn in place."""
    import cv2

    bar = _floor_line(camera, end - half, end + half, 8)
    if len(bar) >= 2:
        cv2.polylines(img, [bar], False, DARK, 5, cv2.LINE_AA, shift=4)
        cv2.polylines(img, [bar], False, colour, 2, cv2.LINE_AA, shift=4)


def draw_steps(rgb: np.ndarray, steps: Any, camera: Any, predicted: Any = None, side_deg: float = 45.0,
               half_width_m: float = 0.3, colour=WHITE, predicted_colour=CYAN) -> np.ndarray:
    """A copy of ``rgb`` with ``steps`` (a ``guide.steps.Steps``, e.g. the ground truth) drawn on the floor
    ahead, left and right (module docstring); ``predicted`` adds another ``Steps``'s end bars and counts."""
    import cv2

    img = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    cam = np.array([camera.forward_offset_m, 0.0])
    for k, (side, angle) in enumerate((("ahead", 0.0), ("left", side_deg), ("right", -side_deg))):
        a = math.radians(angle)
        along, across = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        ray = _floor_line(camera, cam, cam + getattr(steps, f"{side}_m") * along)
        if len(ray) >= 2:
            cv2.polylines(img, [ray], False, DARK, 5, cv2.LINE_AA, shift=4)
            cv2.polylines(img, [ray], False, colour, 2, cv2.LINE_AA, shift=4)
        _end_bar(img, camera, cam + getattr(steps, f"{side}_m") * along, half_width_m * across, colour)
        if predicted is not None:
            _end_bar(img, camera, cam + getattr(predicted, f"{side}_m") * along, half_width_m * across,
                     predicted_colour)
        # The count: at the ray's visible end, or low in the image on its side when none of it is seen.
        anchor = ray[-1] / 16.0 if len(ray) else np.array([(0.5, 0.9, 0.1)[k] * camera.width, camera.height - 30.0])
        n = steps.side(side)
        text = f"{n} step" + ("" if n == 1 else "s")
        tw, th = _text_size(text, 0.5, 1)
        x = int(np.clip(anchor[0] - tw / 2, 4, img.shape[1] - tw - 4))
        y = int(np.clip(anchor[1] - 10, th + 4, img.shape[0] - 30))
        _text(img, text, (x, y), colour, 0.5, 1)
        if predicted is not None:
            _text(img, f"model {predicted.side(side)}", (x, y + th + 8), predicted_colour, 0.5, 1)
    if steps.obstacle is not None:
        _text(img, f"nearest: {steps.obstacle} {steps.obstacle_side}, {steps.obstacle_steps} steps",
              (10, img.shape[0] - 12), colour, 0.5, 1)
    return img


def draw_record(rgb: np.ndarray, record: dict, camera: Any, birdseye: bool = False,
                prediction: bool = False, classes: np.ndarray | None = None, objects: Sequence[dict] | None = None,
                all_classes: bool = False, steps: Any = None, predicted_steps: Any = None) -> np.ndarray:
    """One dataset record drawn with its labels (or, with ``prediction``, what the robot predicted).

    ``classes`` (the frame's class map, at the image's size) and ``objects``
    (its boxes) add its dense labels (``draw_dense``), under the paper A labels;
    ``steps`` (the frame's ground-truth ``Steps``) and ``predicted_steps`` add the
    guide's step distances (``draw_steps``); with ``birdseye`` the top view sits
    to the right of the image.
    """
    if prediction:
        if not isinstance(record.get("prediction"), dict):
            raise ValueError(f"frame {record.get('index')} has no recorded prediction")
        drive, goal, hallway, inter, conf = prediction_fields(record["prediction"])
    else:
        drive, goal, hallway, inter, conf = (record.get("driveable"), record.get("goal"), record.get("hallway"),
                                             record.get("intersection"), None)
    if not prediction and (classes is not None or objects):
        rgb = draw_dense(rgb, classes, objects, all_classes)
    if steps is not None:
        rgb = draw_steps(rgb, steps, camera, predicted_steps)
    over = draw_overlay(rgb, drive, goal, hallway, inter, conf)
    index = record.get("index")
    if index is not None:
        _text(over, f"#{index}", (10, 28), WHITE, 0.6, 1)
    if not birdseye:
        return over
    top = draw_birdseye(drive, camera, goal, size=over.shape[0])
    return np.concatenate([over, top], axis=1)
