"""The dataset's optional dense labels: a per-pixel class map, per-pixel depth and object boxes.

For paper B's tasks (walkable-surface segmentation, named obstacles, their
distance) a frame may carry, besides paper A's four labels, one more record
field, ``dense``, whose three parts are each optional::

    "dense": {"classes": "dense/000000_classes.png",   uint8 PNG of class IDs (contract.SEG_CLASSES),
                                                        255 = unlabelled; 640x360 or a 16:9 fraction of it
              "depth": "dense/000000_depth.png",       uint16 PNG, millimetres of horizontal distance from
                                                        the camera's optical centre; 0 = none (sky, > 65 m)
              "objects": [{"class": "chair",           one of contract.OBJECT_CLASSES
                           "box": [x0, y0, x1, y1],    visible pixels, integer pixel edges: columns
                                                        x0..x1-1, rows y0..y1-1 of the 640x360 frame
                           "contact": [u, v] | null,   where the object meets the floor nearest the camera,
                                                        same pixel-edge coordinates (may lie outside the frame)
                           "ground": [x, y] | null,    that point on the floor, robot frame (x fwd, y left), m
                           "distance_m": 2.31 | null,  its horizontal distance from the camera, m
                           "pixels": 812}]}            visible pixels of the object

Pixel-edge coordinates are LabelMe's and COCO's: (0, 0) is the top-left
corner of the top-left pixel, so a pixel centre is at (u + 0.5, v + 0.5) and
camera.py's pixel (u, v) is (u + 0.5, v + 0.5) here (``contact_distance_m``
does the conversion). The walkable mask is not stored: it is the class map's
``WALKABLE_CLASSES`` pixels (``walkable_mask``). A class map or depth image
smaller than the frame samples it: pixel (i, j) of a half-size image is pixel
(2i, 2j) of the frame, what ``cv2.resize`` with INTER_NEAREST gives; the
simulator writes the class map at 640x360 and the depth at 320x180.

The manifest of a dataset with dense labels gains ``"dense": {"classes": [...],
"walkable": [...], "unlabelled": 255, "depth": "...", "frames": n, "objects":
n}``; a dataset without them is exactly what it was, and a reader that does
not ask for them never opens the files.

Pure: numpy and the standard library; OpenCV is imported only to encode and
decode PNG.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.contract import (
    INPUT_HEIGHT,
    INPUT_WIDTH,
    OBJECT_CLASSES,
    SEG_CLASSES,
    SEG_UNLABELLED,
    WALKABLE_CLASSES,
)
from hallnav.shared.dataset import DatasetError

DENSE = "dense"  # the record field and the folder of the PNG files
DENSE_KEYS = ("classes", "depth", "objects")
OBJECT_KEYS = ("class", "box", "contact", "ground", "distance_m", "pixels")
CLASS_ID = {name: i for i, name in enumerate(SEG_CLASSES)}
WALKABLE_IDS = tuple(CLASS_ID[c] for c in WALKABLE_CLASSES)
MIN_SIZE = (160, 90)  # the smallest class map or depth image: a quarter of the frame
DEPTH_UNITS = "uint16 PNG, millimetres of horizontal distance from the camera; 0 = none"
_MAX_DEPTH_MM = 65535
PNG_COMPRESSION = 6  # zlib level: a 320x180 depth image in ~20 kB for ~9 ms; OpenCV's default makes it ~50 kB


class DenseError(DatasetError):
    """Dense labels that break the format; the message is one line."""


def class_names_table() -> dict[str, Any]:
    """The manifest's ``dense`` description of the classes (the counts are the writer's)."""
    return {"classes": list(SEG_CLASSES), "walkable": list(WALKABLE_CLASSES), "unlabelled": SEG_UNLABELLED,
            "depth": DEPTH_UNITS}


def walkable_mask(classes: np.ndarray) -> np.ndarray:
    """True where the class map shows a walkable class (unlabelled pixels are not walkable)."""
    classes = np.asarray(classes)
    if len(WALKABLE_IDS) == 1:
        return classes == WALKABLE_IDS[0]
    return np.isin(classes, WALKABLE_IDS)


def to_frame_size(image: np.ndarray, width: int = INPUT_WIDTH, height: int = INPUT_HEIGHT) -> np.ndarray:
    """A class map or depth image brought to the frame's size by repeating pixels (no blending of classes)."""
    image = np.asarray(image)
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image
    if width % w or height % h or width // w != height // h:
        raise DenseError(f"a {w}x{h} image does not tile a {width}x{height} frame")
    k = width // w
    return np.repeat(np.repeat(image, k, axis=0), k, axis=1)


def contact_distance_m(camera: Any, contact: Sequence[float]) -> float:
    """Horizontal distance from the camera of the floor point at a ``contact`` pixel (pixel-edge coordinates),
    through the camera model's ground homography; NaN at or above the horizon."""
    x, y = camera.pixel_to_ground(float(contact[0]) - 0.5, float(contact[1]) - 0.5)
    return float(math.hypot(float(x) - camera.forward_offset_m, float(y)))


# ------------------------------------------------------------------ images


def _check_size(shape: tuple[int, ...], what: str) -> None:
    if len(shape) != 2:
        raise DenseError(f"{what} must be a (height, width) image, got shape {shape}")
    h, w = shape
    k = INPUT_WIDTH // w if w else 0
    if not (w >= MIN_SIZE[0] and h >= MIN_SIZE[1] and k and k * w == INPUT_WIDTH and k * h == INPUT_HEIGHT):
        raise DenseError(f"{what} is {w}x{h}, expected {INPUT_WIDTH}x{INPUT_HEIGHT} or a whole fraction of it "
                         f"no smaller than {MIN_SIZE[0]}x{MIN_SIZE[1]}")


def _png(image: np.ndarray, what: str) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise DenseError(f"OpenCV could not encode the {what} as PNG")
    return buf.tobytes()


def encode_classes(classes: np.ndarray) -> bytes:
    """PNG bytes of a uint8 class map (IDs of SEG_CLASSES, or SEG_UNLABELLED)."""
    classes = np.asarray(classes)
    _check_size(classes.shape, "class map")
    if classes.dtype != np.uint8:
        raise DenseError(f"class map is {classes.dtype}, expected uint8 class IDs")
    bad = (classes >= len(SEG_CLASSES)) & (classes != SEG_UNLABELLED)
    if bad.any():
        raise DenseError(f"class map holds ID {int(classes[bad][0])}, expected 0..{len(SEG_CLASSES) - 1} "
                         f"({', '.join(SEG_CLASSES)}) or {SEG_UNLABELLED} (unlabelled)")
    return _png(np.ascontiguousarray(classes), "class map")


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (inf or NaN = none) as the stored uint16 millimetres (0 = none; beyond 65.535 m = none)."""
    d = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        mm = np.rint(d * 1000.0)
        ok = np.isfinite(mm) & (mm <= _MAX_DEPTH_MM) & (d >= 0)
    return np.where(ok, np.maximum(mm, 1.0), 0.0).astype(np.uint16)


def encode_depth(depth_m: np.ndarray) -> bytes:
    """PNG bytes of a depth image in metres (float; inf or NaN where there is none)."""
    depth_m = np.asarray(depth_m)
    _check_size(depth_m.shape, "depth image")
    if not np.issubdtype(depth_m.dtype, np.floating):
        raise DenseError(f"depth is {depth_m.dtype}, expected float metres")
    return _png(depth_to_mm(depth_m), "depth image")


def _decode(data: bytes, flags: int, dtype: type, what: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or img.ndim != 2 or img.dtype != dtype:
        shown = "not a decodable PNG" if img is None else f"a {img.dtype} image of shape {img.shape}"
        raise DenseError(f"{what}: {shown}, expected a one-channel {np.dtype(dtype).name} PNG")
    _check_size(img.shape, what)
    return img


def decode_classes(data: bytes, what: str = "class map") -> np.ndarray:
    """The uint8 class map of PNG bytes."""
    import cv2

    return _decode(data, cv2.IMREAD_UNCHANGED, np.uint8, what)


def decode_depth(data: bytes, what: str = "depth image") -> np.ndarray:
    """Depth in metres (float32, NaN where none) of PNG bytes."""
    import cv2

    mm = _decode(data, cv2.IMREAD_UNCHANGED, np.uint16, what)
    out = mm.astype(np.float32) / np.float32(1000.0)
    out[mm == 0] = np.nan
    return out


# ----------------------------------------------------------------- objects


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def normalise_object(obj: Mapping[str, Any]) -> dict[str, Any]:
    """One object in its stored form (ints, rounded floats, nulls), checked; accepts numpy values."""
    unknown = sorted(set(obj) - set(OBJECT_KEYS))
    if unknown:
        raise DenseError(f"unknown object field {unknown[0]!r} (expected: {', '.join(OBJECT_KEYS)})")
    out: dict[str, Any] = {"class": obj.get("class")}
    box = obj.get("box")
    try:
        out["box"] = [int(v) for v in np.asarray(box).reshape(-1)] if box is not None else None
    except (TypeError, ValueError):
        out["box"] = box
    for key, ndigits in (("contact", 2), ("ground", 3)):
        v = obj.get(key)
        if v is None:
            out[key] = None
            continue
        arr = np.asarray(v, dtype=float).reshape(-1)
        out[key] = [round(float(c), ndigits) for c in arr] if np.all(np.isfinite(arr)) else None
    dist = obj.get("distance_m")
    out["distance_m"] = round(float(dist), 3) if dist is not None and math.isfinite(float(dist)) else None
    if obj.get("pixels") is not None:
        out["pixels"] = int(obj["pixels"])
    validate_object(out)
    return out


def validate_object(obj: Any, where: str = "") -> None:
    """Raise ``DenseError`` naming the first bad field of one object."""
    prefix = f"{where}: " if where else ""
    if not isinstance(obj, dict):
        raise DenseError(f"{prefix}an object is {type(obj).__name__}, expected a JSON object")
    unknown = sorted(set(obj) - set(OBJECT_KEYS))
    if unknown:
        raise DenseError(f"{prefix}unknown object field {unknown[0]!r} (expected: {', '.join(OBJECT_KEYS)})")
    if obj.get("class") not in OBJECT_CLASSES:
        raise DenseError(f"{prefix}object class is {obj.get('class')!r}, expected one of {', '.join(OBJECT_CLASSES)}")
    box = obj.get("box")
    if not (isinstance(box, list) and len(box) == 4 and all(_is_int(v) for v in box)
            and 0 <= box[0] < box[2] <= INPUT_WIDTH and 0 <= box[1] < box[3] <= INPUT_HEIGHT):
        raise DenseError(f"{prefix}object box is {box!r}, expected [x0, y0, x1, y1] integer pixel edges with "
                         f"0 <= x0 < x1 <= {INPUT_WIDTH} and 0 <= y0 < y1 <= {INPUT_HEIGHT}")
    for key in ("contact", "ground"):
        v = obj.get(key)
        if v is not None and not (isinstance(v, list) and len(v) == 2 and all(_is_number(c) for c in v)):
            raise DenseError(f"{prefix}object {key} is {v!r}, expected [x, y] numbers or null")
    d = obj.get("distance_m")
    if d is not None and not (_is_number(d) and d >= 0):
        raise DenseError(f"{prefix}object distance_m is {d!r}, expected metres >= 0 or null")
    n = obj.get("pixels")
    if n is not None and not (_is_int(n) and n >= 0):
        raise DenseError(f"{prefix}object pixels is {n!r}, expected a count >= 0")


# ------------------------------------------------------------------ record


@dataclass(frozen=True)
class EncodedDense:
    """A frame's dense labels ready for ``DatasetWriter``: PNG bytes and normalised objects (any may be None)."""

    classes_png: bytes | None = None
    depth_png: bytes | None = None
    objects: list[dict[str, Any]] | None = None


def encode_dense(classes: np.ndarray | None = None, depth_m: np.ndarray | None = None,
                 objects: Sequence[Mapping[str, Any]] | None = None) -> EncodedDense:
    """Encode and check a frame's dense labels (what a worker process sends to the writer)."""
    return EncodedDense(
        encode_classes(classes) if classes is not None else None,
        encode_depth(depth_m) if depth_m is not None else None,
        [normalise_object(o) for o in objects] if objects is not None else None)


def dense_file_names(index: int) -> dict[str, str]:
    """The paths, relative to the dataset folder, of frame ``index``'s class map and depth image."""
    return {"classes": f"{DENSE}/{index:06d}_classes.png", "depth": f"{DENSE}/{index:06d}_depth.png"}


def _relative(path: Any) -> bool:
    return isinstance(path, str) and bool(path) and not path.startswith("/") and ".." not in Path(path).parts


def validate_dense(dense: Any, where: str = "") -> None:
    """Raise ``DenseError`` naming the first bad part of a record's ``dense`` field."""
    prefix = f"{where}: " if where else ""
    if not isinstance(dense, dict):
        raise DenseError(f"{prefix}field 'dense' is {type(dense).__name__}, expected an object")
    unknown = sorted(set(dense) - set(DENSE_KEYS))
    if unknown:
        raise DenseError(f"{prefix}unknown field 'dense.{unknown[0]}' (expected: {', '.join(DENSE_KEYS)})")
    for key in ("classes", "depth"):
        if key in dense and dense[key] is not None and not _relative(dense[key]):
            raise DenseError(f"{prefix}field 'dense.{key}' is {dense[key]!r}, expected a relative path inside "
                             f"the dataset")
    objects = dense.get("objects")
    if objects is not None:
        if not isinstance(objects, list):
            raise DenseError(f"{prefix}field 'dense.objects' is {type(objects).__name__}, expected a list")
        for k, obj in enumerate(objects):
            validate_object(obj, f"{prefix}dense.objects[{k}]")
