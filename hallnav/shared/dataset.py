"""hallnav's dataset format: JPEG frames, one JSON line of labels per frame, a manifest.

The simulator (``hallnav dataset generate``), the LabelMe importer, training and
the edge's ``--record DIR`` all read and write this one format::

    DIR/images/000000.jpg   640x360 RGB, JPEG quality 95 (OpenCV; same pixels -> same bytes)
    DIR/labels.jsonl        one JSON object per frame, in index order:
        {"index": 0, "image": "images/000000.jpg",
         "hallway": 7,                       directed hallway ID 1..63
         "driveable": [0.41, ...],           64 floats 0..1: for each 10-px column slice,
                                             the fraction of the image height, from the
                                             bottom, that is driveable (paper A §3.2)
         "intersection": 1,                  1 at/after the marker, 0 from 40 cm before and
                                             earlier; null in the 40 cm buffer (paper A §3.3)
         "goal": [0.52, 0.43],               hallway goal point, x/width and y/height
         "pose": {...}, "meta": {...},       optional: where the frame was taken, lighting,
                                             pedestrians, source ...
         "prediction": {...}, "command": {...},   optional: what the robot saw and did (recordings);
                                             prediction uses the Prediction message's names
                                             (hallway, hallway_conf, hallway_filtered,
                                             driveable, intersection, goal)
         "dense": {...}}                     optional: class map, depth and object boxes
                                             (paper B's tasks; dataset_dense.py)
    DIR/dense/000000_classes.png, DIR/dense/000000_depth.png   only with "dense" (dataset_dense.py)
    DIR/manifest.json       {"format": "hallnav-dataset", "version": 1, "map", "map_hash",
                             "camera": CameraModel.to_dict(), "seed", "count",
                             "counts": {task: labelled frames}, "per_hallway": {"7": n},
                             "source": "sim" | "recorded" | "labelme", "created", ...}

A null label means "not labelled for that task": the frame still trains the
other tasks. ``DatasetWriter`` (dataset_writer.py) writes into ``DIR.partial``
and renames it to ``DIR`` only when it is closed without an error, after writing
the manifest last, so a crash never leaves a folder that looks complete;
``read_dataset`` (dataset_reader.py) refuses a folder without a manifest or
whose manifest disagrees with its labels, with one line naming the fault, and
``check_dataset`` (dataset_check.py) validates and summarises a whole folder.
This module holds the format itself: its names and limits, the label and
record checks, and JPEG encoding.

Pure: numpy and the standard library; OpenCV is imported only to encode and
decode JPEG.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH, NUM_COLUMNS, TASKS

FORMAT = "hallnav-dataset"
VERSION = 1
WIDTH, HEIGHT = INPUT_WIDTH, INPUT_HEIGHT
JPEG_QUALITY = 95
SOURCES = ("sim", "recorded", "labelme")
OPTIONAL_FIELDS = ("pose", "meta", "prediction", "command", "dense")  # dense: dataset_dense.py
MANIFEST = "manifest.json"
LABELS = "labels.jsonl"
IMAGES = "images"
PARTIAL_SUFFIX = ".partial"
# The goal may sit a little outside the frame (hallway end beyond the edge of the
# image when the robot is turned); anything further is a labelling error.
GOAL_RANGE = (-1.0, 2.0)
DRIVEABLE_DECIMALS = 5


class DatasetError(ValueError):
    """A dataset folder, manifest or record that cannot be used; the message is one line."""


# ----------------------------------------------------------------- records


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def normalise_labels(labels: Mapping[str, Any] | None) -> dict[str, Any]:
    """The four task labels in their stored form (ints, rounded floats, lists); missing = null.

    Accepts numpy arrays and scalars, so the renderer's and the importer's
    outputs go in as they are; raises ``DatasetError`` naming the bad field.
    """
    labels = dict(labels or {})
    unknown = sorted(set(labels) - set(TASKS))
    if unknown:
        raise DatasetError(f"unknown label {unknown[0]!r} (expected: {', '.join(TASKS)})")
    out: dict[str, Any] = {}
    h = labels.get("hallway")
    if h is not None:
        if isinstance(h, np.integer):
            h = int(h)
        out["hallway"] = h
    else:
        out["hallway"] = None
    d = labels.get("driveable")
    if d is not None:
        arr = np.asarray(d, dtype=float).reshape(-1)
        # Round so labels.jsonl stays compact; 1e-5 of 360 px is far below a pixel.
        out["driveable"] = [round(float(x), DRIVEABLE_DECIMALS) for x in arr]
    else:
        out["driveable"] = None
    i = labels.get("intersection")
    if i is not None:
        if isinstance(i, (bool, np.bool_)):
            i = int(i)
        elif isinstance(i, (np.integer, float, np.floating)) and float(i) in (0.0, 1.0):
            i = int(i)
        out["intersection"] = i
    else:
        out["intersection"] = None
    g = labels.get("goal")
    if g is not None:
        out["goal"] = [round(float(x), 6) for x in np.asarray(g, dtype=float).reshape(-1)]
    else:
        out["goal"] = None
    validate_labels(out)
    return out


def validate_labels(rec: Mapping[str, Any], where: str = "") -> None:
    """Raise ``DatasetError`` naming the first bad task label of ``rec`` (null is fine)."""
    prefix = f"{where}: " if where else ""

    def bad(name: str, expected: str) -> DatasetError:
        value = rec.get(name)
        shown = repr(value)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        return DatasetError(f"{prefix}field {name!r} is {shown}, expected {expected} or null")

    h = rec.get("hallway")
    if h is not None and not (_is_int(h) and 1 <= h <= 63):
        raise bad("hallway", "a directed hallway ID 1..63")
    d = rec.get("driveable")
    if d is not None:
        if not isinstance(d, list) or len(d) != NUM_COLUMNS:
            raise bad("driveable", f"a list of {NUM_COLUMNS} floats 0..1")
        for k, x in enumerate(d):
            if not _is_number(x) or not 0.0 <= x <= 1.0:
                raise DatasetError(f"{prefix}field 'driveable'[{k}] is {x!r}, expected a float 0..1")
    i = rec.get("intersection")
    if i is not None and not (_is_int(i) and i in (0, 1)):
        raise bad("intersection", "0 or 1")
    g = rec.get("goal")
    if g is not None:
        lo, hi = GOAL_RANGE
        if not isinstance(g, list) or len(g) != 2 or not all(_is_number(c) and lo <= c <= hi for c in g):
            raise bad("goal", f"[x, y] as fractions of width and height ({lo:g}..{hi:g})")


def validate_record(rec: Any, index: int, where: str = "") -> None:
    """Raise ``DatasetError`` naming the bad field of one labels.jsonl object."""
    prefix = f"{where}: " if where else ""
    if not isinstance(rec, dict):
        raise DatasetError(f"{prefix}expected a JSON object, got {type(rec).__name__}")
    if rec.get("index") != index or not _is_int(rec.get("index")):
        raise DatasetError(f"{prefix}field 'index' is {rec.get('index')!r}, expected {index}")
    image = rec.get("image")
    if not isinstance(image, str) or not image or image.startswith("/") or ".." in Path(image).parts:
        raise DatasetError(f"{prefix}field 'image' is {image!r}, expected a relative path inside the dataset")
    missing = [t for t in TASKS if t not in rec]
    if missing:
        raise DatasetError(f"{prefix}field {missing[0]!r} is missing (write null for an unlabelled task)")
    validate_labels(rec, where)
    allowed = {"index", "image", *TASKS, *OPTIONAL_FIELDS}
    unknown = sorted(set(rec) - allowed)
    if unknown:
        raise DatasetError(f"{prefix}unknown field {unknown[0]!r} (expected: {', '.join(sorted(allowed))})")
    for name in OPTIONAL_FIELDS:
        if name in rec and rec[name] is not None and not isinstance(rec[name], dict):
            raise DatasetError(f"{prefix}field {name!r} is {type(rec[name]).__name__}, expected an object or null")
    if rec.get("dense") is not None:
        from hallnav.shared.dataset_dense import validate_dense

        validate_dense(rec["dense"], where)


def image_name(index: int) -> str:
    return f"{IMAGES}/{index:06d}.jpg"


def driveable_from_mask(mask: np.ndarray, reduce: str = "min") -> np.ndarray:
    """Paper A's 64 driveable values from a per-pixel driveable mask (True = driveable).

    For every pixel column, the driveable run is counted from the bottom row
    upward and stops at the first non-driveable pixel (a table, a pedestrian,
    a region left out of the labelled polygon); its length over the image
    height is that column's value. A 10-px slice takes the *minimum* of its
    columns (``reduce="min"``, the default): the boundary may not promise free
    floor that one of the slice's columns does not have, which is what the
    safety rule needs. ``reduce="centre"`` takes the slice's column 5 instead.
    The mask may have any width that is a multiple of 64.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2 or mask.shape[1] % NUM_COLUMNS:
        raise ValueError(f"driveable mask must be (height, width) with width a multiple of {NUM_COLUMNS}, "
                         f"got shape {mask.shape}")
    h, w = mask.shape
    blocked = ~mask[::-1]  # row 0 = bottom of the image
    run = np.where(blocked.any(axis=0), blocked.argmax(axis=0), h)  # driveable rows from the bottom
    per_slice = run.reshape(NUM_COLUMNS, w // NUM_COLUMNS)
    if reduce == "min":
        value = per_slice.min(axis=1)
    elif reduce == "centre":
        value = per_slice[:, per_slice.shape[1] // 2]
    else:
        raise ValueError(f"reduce must be 'min' or 'centre', got {reduce!r}")
    return value.astype(np.float64) / h


# ------------------------------------------------------------------ images


def encode_jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of a 640x360 RGB uint8 frame; the same pixels always give the same bytes."""
    import cv2

    rgb = np.asarray(rgb)
    if rgb.shape != (HEIGHT, WIDTH, 3) or rgb.dtype != np.uint8:
        raise DatasetError(f"frame is shape {rgb.shape} dtype {rgb.dtype}, expected ({HEIGHT}, {WIDTH}, 3) uint8 RGB")
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality), cv2.IMWRITE_JPEG_OPTIMIZE, 0])
    if not ok:
        raise DatasetError("OpenCV could not encode the frame as JPEG")
    return buf.tobytes()


def decode_image(data: bytes, what: str = "image") -> np.ndarray:
    """RGB uint8 of encoded image bytes (JPEG or PNG); raises ``DatasetError`` if undecodable."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetError(f"{what}: not a decodable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def load_image_file(path: str | Path) -> np.ndarray:
    """One frame as (360, 640, 3) uint8 RGB; another size is an error, not a resize."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError:
        raise DatasetError(f"{path}: image missing or unreadable") from None
    rgb = decode_image(data, str(path))
    if rgb.shape[:2] != (HEIGHT, WIDTH):
        raise DatasetError(f"{path}: image is {rgb.shape[1]}x{rgb.shape[0]}, expected {WIDTH}x{HEIGHT}")
    return rgb
