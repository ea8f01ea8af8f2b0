"""Labelled datasets in hallnav's format, and paper A's augmentations.

A dataset is a folder written by ``hallnav dataset generate`` (or an importer)::

    DIR/manifest.json    {"format": "hallnav-dataset", "version": 1, "map": ..., "map_hash": ..., ...}
    DIR/labels.jsonl     one frame per line: {"index", "image", "hallway", "driveable",
                         "intersection", "goal"}; null = not labelled for that task
    DIR/images/...       640x360 RGB images

manifest.json is written last, so a folder without it is an incomplete dataset
and is refused. Labels become dense arrays plus a per-task mask, so a frame
that lacks one label still trains the others.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hallnav.training.model import INPUT_SIZE, NUM_COLUMNS

FORMAT = "hallnav-dataset"
VERSION = 1


class DatasetError(ValueError):
    """A dataset folder or frame that cannot be used; the message is one line."""


@dataclass
class Labels:
    """Dense labels for N frames; ``mask[task]`` is True where the frame has that label."""

    hallway: np.ndarray        # (N,) int64, -1 where unlabelled
    driveable: np.ndarray      # (N,64) float32, 0 where unlabelled
    intersection: np.ndarray   # (N,) float32, -1 where unlabelled
    goal: np.ndarray           # (N,2) float32, normalised x,y; 0 where unlabelled
    mask: dict[str, np.ndarray]

    def subset(self, idx: np.ndarray) -> "Labels":
        return Labels(self.hallway[idx], self.driveable[idx], self.intersection[idx], self.goal[idx],
                      {k: v[idx] for k, v in self.mask.items()})


@dataclass
class Dataset:
    root: Path
    manifest: dict
    images: list[str]          # paths relative to root
    labels: Labels

    def __len__(self) -> int:
        return len(self.images)

    @property
    def map_hash(self) -> str | None:
        return self.manifest.get("map_hash")

    def load_image(self, i: int) -> np.ndarray:
        return load_image(self.root / self.images[i])


def load_image(path: Path) -> np.ndarray:
    """Read one frame as (360,640,3) uint8 RGB; any other size is an error, not a resize."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetError(f"{path}: missing or unreadable image")
    w, h = INPUT_SIZE
    if bgr.shape[:2] != (h, w):
        raise DatasetError(f"{path}: image is {bgr.shape[1]}x{bgr.shape[0]}, expected {w}x{h}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def open_dataset(root: str | Path) -> Dataset:
    """Read manifest and labels of a complete dataset; raises DatasetError naming the fault."""
    root = Path(root)
    manifest_path = root / "manifest.json"
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    if not manifest_path.is_file():
        raise DatasetError(f"{root}: no manifest.json — not a dataset, or still being written")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{manifest_path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise DatasetError(f"{manifest_path}: expected format {FORMAT!r} version {VERSION}, "
                           f"got {manifest.get('format')!r} version {manifest.get('version')!r}")
    images, rows = [], []
    labels_path = root / "labels.jsonl"
    try:
        lines = labels_path.read_text().splitlines()
    except OSError:
        raise DatasetError(f"{labels_path}: cannot read labels") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{labels_path}:{n}: not valid JSON ({exc.msg})") from None
        if not isinstance(row, dict) or not isinstance(row.get("image"), str):
            raise DatasetError(f"{labels_path}:{n}: expected an object with an 'image' path")
        images.append(row["image"])
        rows.append((n, row))
    if not rows:
        raise DatasetError(f"{labels_path}: no frames")
    return Dataset(root, manifest, images, _dense_labels(rows, labels_path))


def _dense_labels(rows: list[tuple[int, dict]], where: Path) -> Labels:
    n = len(rows)
    hallway = np.full(n, -1, np.int64)
    drive = np.zeros((n, NUM_COLUMNS), np.float32)
    inter = np.full(n, -1.0, np.float32)
    goal = np.zeros((n, 2), np.float32)
    mask = {t: np.zeros(n, bool) for t in ("hallway", "driveable", "intersection", "goal")}
    for i, (line, row) in enumerate(rows):
        def bad(field: str, expected: str) -> DatasetError:
            return DatasetError(f"{where}:{line}: field {field!r} is {row.get(field)!r}, expected {expected} or null")

        if row.get("hallway") is not None:
            v = row["hallway"]
            if not isinstance(v, int) or not 1 <= v <= 63:
                raise bad("hallway", "a directed hallway ID 1..63")
            hallway[i], mask["hallway"][i] = v, True
        if row.get("driveable") is not None:
            v = row["driveable"]
            if not isinstance(v, list) or len(v) != NUM_COLUMNS:
                raise bad("driveable", f"{NUM_COLUMNS} floats 0..1")
            arr = np.asarray(v, np.float32)
            if not np.all(np.isfinite(arr)) or arr.min() < -1e-6 or arr.max() > 1 + 1e-6:
                raise bad("driveable", f"{NUM_COLUMNS} floats 0..1")
            drive[i], mask["driveable"][i] = np.clip(arr, 0, 1), True
        if row.get("intersection") is not None:
            v = row["intersection"]
            if v not in (0, 1):
                raise bad("intersection", "0 or 1")
            inter[i], mask["intersection"][i] = float(v), True
        if row.get("goal") is not None:
            v = row["goal"]
            if not isinstance(v, list) or len(v) != 2 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in v):
                raise bad("goal", "[x, y] normalised")
            goal[i], mask["goal"][i] = v, True
    return Labels(hallway, drive, inter, goal, mask)


# ---------------------------------------------------------------- augmentation

@dataclass(frozen=True)
class AugmentConfig:
    """Paper A §4.3: brightness and noise for every task; geometric distortion
    (with the goal label moved along) for localisation and goal only."""

    brightness: float = 0.35      # gain drawn from [1-b, 1+b]
    offset: float = 20.0          # additive, in grey levels
    noise_sigma: float = 8.0      # max std of Gaussian pixel noise
    rotate_deg: float = 4.0
    scale: float = 0.08
    shift: float = 0.05           # fraction of width/height
    perspective: float = 0.04     # corner jitter, fraction of size


def photometric(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    import cv2

    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    offset = rng.uniform(-cfg.offset, cfg.offset)
    sigma = rng.uniform(0, cfg.noise_sigma)
    img = cv2.convertScaleAbs(rgb, alpha=gain, beta=offset)   # saturating, in uint8
    if sigma > 0:
        # OpenCV's generator is 5x faster than numpy's here; seed it from ours to stay reproducible.
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        noise = np.empty(img.shape, np.int16)
        cv2.randn(noise, 0, sigma)
        img = np.clip(img.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    return img


def geometric(rgb: np.ndarray, goal: np.ndarray | None, cfg: AugmentConfig,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """Random rotation/scale/shift/perspective; the goal point moves with the image."""
    import cv2

    h, w = rgb.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    a = math.radians(rng.uniform(-cfg.rotate_deg, cfg.rotate_deg))
    s = 1 + rng.uniform(-cfg.scale, cfg.scale)
    c, sn = math.cos(a) * s, math.sin(a) * s
    centre = np.float32([w / 2, h / 2])
    shift = np.float32([rng.uniform(-cfg.shift, cfg.shift) * w, rng.uniform(-cfg.shift, cfg.shift) * h])
    dst = (src - centre) @ np.float32([[c, sn], [-sn, c]]) + centre + shift
    dst += rng.uniform(-cfg.perspective, cfg.perspective, (4, 2)).astype(np.float32) * np.float32([w, h])
    H = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
    out = cv2.warpPerspective(rgb, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    if goal is None:
        return out, None
    p = H @ np.array([goal[0] * w, goal[1] * h, 1.0])
    return out, np.array([p[0] / p[2] / w, p[1] / p[2] / h], np.float32)
