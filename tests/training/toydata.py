"""A tiny dataset in hallnav's format, drawn with rectangles, for the training tests.

Each frame has a background colour per hallway ID (localisation), a grey floor
whose top edge is the driveable boundary, a white band when "at an
intersection", and a dot at the goal point; about a fifth of the frames lack
each label (null), so masking is exercised.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = {1: (200, 60, 60), 2: (60, 200, 60), 3: (60, 60, 200)}


def write_toy_dataset(root: Path, n: int = 48, seed: int = 0, map_name: str = "toy",
                      map_hash: str = "0badc0de", hallways=(1, 2, 3)) -> Path:
    rng = np.random.default_rng(seed)
    root = Path(root)
    (root / "images").mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(n):
        hid = int(hallways[k % len(hallways)])
        img = np.zeros((360, 640, 3), np.uint8)
        img[:] = COLOURS.get(hid, (120, 120, 40))
        level = rng.uniform(0.2, 0.6)
        slope = rng.uniform(-0.2, 0.2)
        cols = np.clip(level + slope * (np.arange(64) - 32) / 32, 0.05, 0.95)
        for c, f in enumerate(cols):
            top = int(round(360 * (1 - f)))
            img[top:, c * 10:(c + 1) * 10] = (110, 110, 110)
        inter = int(rng.random() < 0.5)
        if inter:
            img[300:320, :] = (255, 255, 255)
        gx, gy = rng.uniform(0.2, 0.8), rng.uniform(0.3, 0.5)
        cv2.circle(img, (int(gx * 640), int(gy * 360)), 12, (255, 0, 255), -1)
        name = f"images/{k:06d}.jpg"
        cv2.imwrite(str(root / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])

        def maybe(v):
            return None if rng.random() < 0.2 else v

        rows.append({"index": k, "image": name, "hallway": maybe(hid), "driveable": maybe(cols.round(4).tolist()),
                     "intersection": maybe(inter), "goal": maybe([round(gx, 4), round(gy, 4)])})
    (root / "labels.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    counts = {t: sum(r[t] is not None for r in rows) for t in ("hallway", "driveable", "intersection", "goal")}
    manifest = {"format": "hallnav-dataset", "version": 1, "map": map_name, "map_hash": map_hash,
                "source": "sim", "seed": seed, "count": n, "counts": counts,
                "per_hallway": {str(h): sum(r["hallway"] == h for r in rows) for h in hallways}}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root
