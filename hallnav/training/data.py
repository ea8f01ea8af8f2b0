"""Labelled datasets in hallnav's format, and paper A's augmentations.

A dataset is a folder written by ``hallnav dataset generate`` (or an importer)::

    DIR/manifest.json    {"format": "hallnav-dataset", "version": 1, "map": ..., "map_hash": ..., ...}
    DIR/labels.jsonl     one frame per line: {"index", "image", "hallway", "driveable",
                         "intersection", "goal"}; null = not labelled for that task
    DIR/images/...       640x360 RGB images

Reading and validation are hallnav.shared.dataset's (the one reader of the
format); here the labels become dense arrays plus a per-task mask, so a frame
that lacks one label still trains the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hallnav.shared.dataset import DatasetError, load_image_file
from hallnav.shared.dataset_reader import iter_label_arrays, read_dataset

__all__ = ["DatasetError", "Dataset", "Labels", "open_dataset", "load_image", "AugmentConfig",
           "photometric", "geometric", "mirror"]

@dataclass
class Labels:
    """Dense labels for N frames; ``mask[task]`` is True where the frame has that label."""

    hallway: np.ndarray        # (N,) int64, -1 where unlabelled
    driveable: np.ndarray      # (N,64) float32, 0 where unlabelled
    intersection: np.ndarray   # (N,) float32, -1 where unlabelled
    goal: np.ndarray           # (N,2) float32, normalised x,y; 0 where unlabelled
    mask: dict[str, np.ndarray]

    def subset(self, idx: np.ndarray) -> Labels:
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
    return load_image_file(path)


def open_dataset(root: str | Path) -> Dataset:
    """Read a complete dataset (hallnav.shared.dataset validates it) into dense arrays + masks."""
    ds = read_dataset(root)
    arrays = iter_label_arrays(ds)
    mask = {"hallway": arrays["hallway"] >= 0, "driveable": ~np.isnan(arrays["driveable"]).any(axis=1),
            "intersection": ~np.isnan(arrays["intersection"]), "goal": ~np.isnan(arrays["goal"]).any(axis=1)}
    labels = Labels(hallway=arrays["hallway"], driveable=np.nan_to_num(arrays["driveable"], nan=0.0),
                    intersection=np.where(mask["intersection"], arrays["intersection"], -1.0).astype(np.float32),
                    goal=np.nan_to_num(arrays["goal"], nan=0.0), mask=mask)
    if len(ds) == 0:
        raise DatasetError(f"{ds.root}: dataset has no frames")
    return Dataset(ds.root, ds.manifest, [r["image"] for r in ds.records], labels)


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


def mirror(rgb: np.ndarray) -> np.ndarray:
    """The frame flipped left to right (its labels: ``train.mirror_goal`` and reversed columns)."""
    return np.ascontiguousarray(rgb[:, ::-1])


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
