"""The network's guide outputs on the robot: boxes from the centre-point heatmaps, floor from the mask (numpy).

The detection head (hallnav.training.guide_heads) gives per class a heatmap on the stride-8 grid and per
cell a box size and centre offset. A detection is a cell that is the largest of its 3x3 neighbourhood in its
class's map and above ``threshold``; its box is the cell's size around the offset centre. Where it stands:
the middle of the box's bottom edge, on the floor through the camera's homography.

The walkable mask gives the guide its floor: in every column of the mask, where the walkable floor ends,
found to a fraction of a row and put on the floor through the homography, as the virtual scan puts paper
A's 64-column boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH, OBJECT_CLASSES

STRIDE = 8


@dataclass(frozen=True)
class Detection:
    name: str
    score: float
    box: tuple[float, float, float, float]   # x0, y0, x1, y1 in 640x360 pixels

    @property
    def foot(self) -> tuple[float, float]:
        """The pixel where it stands on the floor: the middle of its box's bottom edge."""
        return (self.box[0] + self.box[2]) / 2.0, self.box[3]


def _peaks(heat: np.ndarray) -> np.ndarray:
    """Cells that are the maximum of their 3x3 neighbourhood (per class)."""
    padded = np.pad(heat, ((0, 0), (1, 1), (1, 1)), constant_values=-np.inf)
    h, w = heat.shape[1:]
    best = np.max(np.stack([padded[:, dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)]), axis=0)
    return heat >= best


def decode(heat: np.ndarray, box: np.ndarray, threshold: float = 0.3, top_k: int = 20,
           classes: tuple[str, ...] = OBJECT_CLASSES) -> list[Detection]:
    """Detections from one frame's heatmaps (K, H, W; probabilities) and boxes (4, H, W), best first."""
    keep = _peaks(heat) & (heat >= threshold)
    k, ys, xs = np.nonzero(keep)
    if len(k) == 0:
        return []
    scores = heat[k, ys, xs]
    order = np.argsort(-scores)[:top_k]
    out = []
    for i in order:
        c, y, x = int(k[i]), int(ys[i]), int(xs[i])
        bw, bh, ox, oy = (float(v) for v in box[:, y, x])
        cx, cy = (x + ox) * STRIDE, (y + oy) * STRIDE
        half_w, half_h = max(bw, 0.0) * STRIDE / 2, max(bh, 0.0) * STRIDE / 2
        out.append(Detection(classes[c], float(scores[i]),
                             (max(0.0, cx - half_w), max(0.0, cy - half_h),
                              min(float(INPUT_WIDTH), cx + half_w), min(float(INPUT_HEIGHT), cy + half_h))))
    return out


def walkable_points(walkable: np.ndarray, projector, threshold: float = 0.5) -> np.ndarray:
    """Where the walkable floor ends in each column of a walkable probability map (H, W): robot-frame floor
    points (W, 2), through ``projector`` (a ``perception.Projector``).

    The end is the first cell from the bottom below ``threshold``, placed between it and the cell under it
    where the probability crosses the threshold (linearly): at 90 rows one row far off is several steps.
    A column walkable to the top, or ending above the horizon or beyond the range, ends at the range."""
    h, w = walkable.shape
    cam = projector.camera
    col = walkable[::-1].T                                  # (W, H), from the bottom up
    below = col < threshold
    first = np.where(below.any(axis=1), below.argmax(axis=1), h)
    k = np.clip(first, 1, h - 1)
    p0, p1 = col[np.arange(w), k - 1], col[np.arange(w), k]
    frac = np.clip((p0 - threshold) / np.maximum(p0 - p1, 1e-6), 0.0, 1.0)
    rows = np.where(first == 0, 0.0, np.where(first >= h, float(h), first - 0.5 + frac))   # cells from the bottom
    u = (np.arange(w) + 0.5) * cam.width / w
    v = cam.height - rows * cam.height / h
    d = projector._rays(u, v)
    down = d[:, 2] < -1e-9
    t = np.divide(cam.mount_height_m, -d[:, 2], out=np.full(w, np.inf), where=down)
    x, y = cam.forward_offset_m + t * d[:, 0], t * d[:, 1]
    ends = down & (first < h)
    bearing = np.where(ends, np.arctan2(y, x), np.arctan2(d[:, 1], d[:, 0]))   # as Projector.scan's points
    r = np.where(ends, np.hypot(x, y), np.inf)
    r = np.minimum(r, projector.max_range_m)
    return np.stack([r * np.cos(bearing), r * np.sin(bearing)], axis=1)
