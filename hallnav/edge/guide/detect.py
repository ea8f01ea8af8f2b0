"""The network's guide outputs on the robot: boxes from the centre-point heatmaps, floor from the mask (numpy).

The detection head (hallnav.training.guide_heads) gives per class a heatmap on the stride-8 grid and per
cell a box size and centre offset. A detection is a cell that is the largest of its 3x3 neighbourhood in its
class's map and above ``threshold``; its box is the cell's size around the offset centre. Where it stands:
the middle of the box's bottom edge, on the floor through the camera's homography.

The walkable mask becomes 64 driveable column fractions (the lowest non-walkable pixel of each column,
from the bottom), so the same projection that makes the virtual scan from paper A's boundary makes the
guide's floor points from the segmentation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH, NUM_COLUMNS, OBJECT_CLASSES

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


def walkable_columns(walkable: np.ndarray, threshold: float = 0.5, columns: int = NUM_COLUMNS) -> np.ndarray:
    """A walkable probability map (H, W) as ``columns`` fractions of the height, from the bottom, that are
    walkable without a break -- the driveable boundary's form."""
    h, w = walkable.shape
    free = walkable >= threshold
    out = np.zeros(columns, np.float32)
    for c in range(columns):
        col = free[:, c * w // columns:(c + 1) * w // columns].mean(axis=1) >= 0.5
        blocked = np.flatnonzero(~col[::-1])
        out[c] = (blocked[0] if len(blocked) else h) / h
    return out
