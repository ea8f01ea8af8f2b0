"""The training curve as a PNG, drawn with OpenCV (no plotting library needed).

Left: phase-2 training loss per task (log scale). Right: validation error per
task in percent of paper A's Table 1 figure (the dashed line at 100 % is the
paper's figure), so four tasks with different units share one axis.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hallnav.shared import atomic
from hallnav.training.metrics import PAPER_TABLE1

COLOURS = {"hallway": (200, 80, 30), "driveable": (40, 160, 40), "intersection": (30, 30, 200),
           "goal": (160, 40, 160)}


def _panel(img, x0, y0, w, h, title, series, log, ylabel, hline=None):
    import cv2

    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), (0, 0, 0), 1)
    cv2.putText(img, title, (x0, y0 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    pts = [(x, y) for s in series.values() for x, y in s if y is not None and (y > 0 or not log)]
    if not pts:
        return
    xs = [p[0] for p in pts]
    ys = [math.log10(p[1]) if log else p[1] for p in pts]
    if hline is not None:
        ys.append(hline)
    xmin, xmax = min(xs), max(xs) if max(xs) > min(xs) else min(xs) + 1
    ymin, ymax = min(ys), max(ys) if max(ys) > min(ys) else min(ys) + 1

    def to_px(x, y):
        yy = math.log10(y) if log else y
        return (int(x0 + (x - xmin) / (xmax - xmin) * w), int(y0 + h - (yy - ymin) / (ymax - ymin) * h))

    if hline is not None:
        yy = int(y0 + h - (hline - ymin) / (ymax - ymin) * h)
        for xx in range(x0, x0 + w, 12):
            cv2.line(img, (xx, yy), (min(xx + 6, x0 + w), yy), (120, 120, 120), 1)
    for k, (task, s) in enumerate(series.items()):
        s = [(x, y) for x, y in s if y is not None and (y > 0 or not log)]
        for a, b in zip(s[:-1], s[1:]):
            cv2.line(img, to_px(*a), to_px(*b), COLOURS[task], 2, cv2.LINE_AA)
        cv2.putText(img, task, (x0 + 8, y0 + 18 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, COLOURS[task], 1,
                    cv2.LINE_AA)
    lo = 10 ** ymin if log else ymin
    hi = 10 ** ymax if log else ymax
    for val, yy in ((lo, y0 + h), (hi, y0 + 12)):
        cv2.putText(img, f"{val:.3g}", (x0 - 52, yy), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (x0, y0 + h + 32), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"step {xmin:.0f}..{xmax:.0f}", (x0 + w - 130, y0 + h + 16), cv2.FONT_HERSHEY_SIMPLEX,
                0.4, (0, 0, 0), 1, cv2.LINE_AA)


def plot_history(history: Path, out: Path) -> Path:

    loss = {t: [] for t in COLOURS}
    val = {t: [] for t in COLOURS}
    for line in Path(history).read_text().splitlines():
        e = json.loads(line)
        if e.get("phase") == 2 and "loss" in e:
            for t, v in e["loss"].items():
                loss[t].append((e["step"], v))
        if e.get("val"):
            step = e.get("step", 0) if e.get("phase") == 2 else 0
            for t, v in e["val"].items():
                if v is not None:
                    val[t].append((step, 100 * v / PAPER_TABLE1[t]))
    img = np.full((420, 1000, 3), 255, np.uint8)
    _panel(img, 70, 40, 380, 320, "phase 2 training loss", loss, True, "loss (log)")
    _panel(img, 580, 40, 380, 320, "validation error, % of paper A Table 1", val, True, "% of paper (log)",
           hline=2.0)
    atomic.write_image(out, img)
    return out
