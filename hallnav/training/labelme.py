"""LabelMe annotations of real camera frames -> hallnav dataset records (paper A §3).

Usage:
    hallnav dataset import-labelme --map deploy/maps/default.yaml --out data/real labelme/
    from hallnav.training.labelme import convert_file
    rgb, labels, meta = convert_file("frame_0001.json", map_)

Paper A labels each frame by hand: a polygon outlining the free space from the
bottom of the image upward (stairs, gaps between pillars, the floor under
tables are left out of it), the hallway goal point, the directed hallway and
whether the robot has reached the intersection marker. In LabelMe:

* **driveable**: polygons (or rectangles) labelled ``driveable`` or ``free``.
  Several are united. Shapes labelled ``not_driveable``, ``exclude`` or
  ``obstacle`` are cut out of them, for regions a single LabelMe polygon
  cannot leave out. No driveable shape = the frame is not labelled for the task.
* **edges**: annotators click *near* the image border, not on it, so polygon
  points within ``SNAP_PX`` (4 px at 640x360) of a border are moved onto it;
  otherwise a polygon drawn to y=357 would leave the bottom rows, and with
  them every column, "not driveable".
* **conversion** to the 64 values: the polygons are rasterised at 640x360 (a
  pixel is driveable when its *centre* lies inside, LabelMe's coordinates
  having (0, 0) at the top-left corner of the top-left pixel); each pixel
  column's value is the driveable run counted up from the bottom row, over
  360; each 10-px slice takes the **minimum** of its ten columns
  (``hallnav.shared.dataset.driveable_from_mask``), so a thin obstacle inside a
  slice is never labelled free.
* **classes** (paper B's walkable-surface segmentation, optional): polygons
  or rectangles labelled with a class of ``contract.SEG_CLASSES`` (``floor``
  or ``walkable``, ``grass``, ``wall``, ``sky``, ``person``, ``table``,
  ``chair``, ``pillar``, ``obstacle``; ``ALIASES`` lists a few more names)
  give the frame a class map (dataset_dense.py), rasterised like the driveable
  polygons: the floor first (``driveable``/``free`` shapes are floor too),
  then sky, grass and wall, then the objects, each group in file order, so an
  object drawn inside the floor polygon cuts it whatever the order; the
  exclusion shapes then turn what is still floor under them into unlabelled
  (255), as are pixels no shape covers. Each person/table/chair/pillar/obstacle
  shape is also an object box (its pixels' bounding box; no distance: a hand
  label has none). The driveable label is then the class map's walkable
  mask, which is the rule above for a frame labelled with paper A's names
  only. A frame gets a class map only when a shape uses a class name beyond
  paper A's (``driveable``, ``free``, ``not_driveable``, ``exclude``,
  ``obstacle``), so a file labelled for paper A imports exactly as before.
* **goal**: one point labelled ``goal``, stored as (x/width, y/height).
* **hallway**: an image flag ``hallway:12`` (or ``hallway_12``) set to true, or
  a shape labelled ``hallway:12``; it must be a directed ID of the map.
* **intersection**: the image flag ``intersection`` (true -> 1, false -> 0);
  ``no_intersection: true`` -> 0; absent, or ``intersection_buffer: true``
  (the 40 cm zone paper A leaves out) -> unlabelled.
* the image comes from ``imageData`` (base64) if present, else ``imagePath``
  next to the JSON file; it is resized to 640x360 (area filter) and the
  labels scaled with it. An aspect ratio other than 16:9 is refused rather
  than silently stretched.

Pure apart from OpenCV for decoding and resizing; raises ``LabelmeError`` with
one line naming the file and the shape at fault.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.contract import OBJECT_CLASSES, SEG_CLASSES, SEG_UNLABELLED
from hallnav.shared.dataset import HEIGHT, WIDTH, decode_image, driveable_from_mask
from hallnav.shared.dataset_dense import CLASS_ID, EncodedDense, encode_dense, walkable_mask
from hallnav.shared.dataset_writer import DatasetWriter

DRIVEABLE_LABELS = {"driveable", "drivable", "free"}
EXCLUDE_LABELS = {"not_driveable", "exclude", "obstacle"}
GOAL_LABELS = {"goal"}
# Label names of the class map's classes beyond the classes' own names (contract.SEG_CLASSES).
ALIASES = {"walkable": "floor", "ceiling": "sky", "other": "sky", "pedestrian": "person",
           "people": "person", "desk": "table", "column": "pillar", "hedge": "wall"}
# Painting order of the class map: floor first, then sky, grass and wall, then the objects on top.
_RANK = {**{c: 1 for c in SEG_CLASSES}, "floor": 0, **{c: 2 for c in OBJECT_CLASSES}}
_CUT = "exclude"  # the exclusion shapes' entry in the area list
_HALLWAY_RE = re.compile(r"^hallway[:_ ]?(\d+)$")
ASPECT_TOLERANCE = 0.02
SNAP_PX = 4.0  # at 640x360: polygon points this close to a border are put on it


class LabelmeError(ValueError):
    """A LabelMe file that cannot be converted; one line naming the file and the fault."""


def polygon_mask(polygons: Iterable[np.ndarray], width: int, height: int) -> np.ndarray:
    """Pixels whose centre lies inside any polygon (even-odd rule per polygon), as a bool mask."""
    xs = np.arange(width) + 0.5
    ys = np.arange(height) + 0.5
    px, py = np.meshgrid(xs, ys)
    out = np.zeros((height, width), bool)
    for poly in polygons:
        poly = np.asarray(poly, float)
        inside = np.zeros((height, width), bool)
        x0, y0 = poly[:, 0], poly[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        for ax, ay, bx, by in zip(x0, y0, x1, y1):
            if ay == by:
                continue
            # Crossing test of a ray toward +x: edge spans the pixel centre's row (half-open).
            spans = (ay > py) != (by > py)
            x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
            inside ^= spans & (px < x_cross)
        out |= inside
    return out


def snap_to_border(poly: np.ndarray, width: int = WIDTH, height: int = HEIGHT, tol: float = SNAP_PX) -> np.ndarray:
    """Polygon points within ``tol`` px of an image border moved onto it (and clipped to the image)."""
    p = np.asarray(poly, float).copy()
    p[:, 0] = np.where(p[:, 0] < tol, 0.0, np.where(p[:, 0] > width - tol, float(width), p[:, 0]))
    p[:, 1] = np.where(p[:, 1] < tol, 0.0, np.where(p[:, 1] > height - tol, float(height), p[:, 1]))
    return p


def _shape_points(shape: dict, where: str) -> np.ndarray:
    pts = shape.get("points")
    try:
        arr = np.asarray(pts, dtype=float)
    except (TypeError, ValueError):
        arr = np.zeros((0,))
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0 or not np.all(np.isfinite(arr)):
        raise LabelmeError(f"{where}: 'points' is {str(pts)[:60]}, expected a list of [x, y] pairs")
    return arr


def _area_polygon(shape: dict, where: str) -> np.ndarray:
    kind = shape.get("shape_type") or "polygon"
    pts = _shape_points(shape, where)
    if kind == "rectangle":
        if len(pts) != 2:
            raise LabelmeError(f"{where}: a rectangle needs 2 corner points, got {len(pts)}")
        (xa, ya), (xb, yb) = pts
        return np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]])
    if kind != "polygon":
        raise LabelmeError(f"{where}: shape_type {kind!r} for an area, expected polygon or rectangle")
    if len(pts) < 3:
        raise LabelmeError(f"{where}: a polygon needs at least 3 points, got {len(pts)}")
    return pts


def _load_rgb(doc: dict, path: Path) -> np.ndarray:
    data = doc.get("imageData")
    if data:
        try:
            raw = base64.b64decode(data, validate=False)
        except (binascii.Error, ValueError, TypeError):
            raise LabelmeError(f"{path}: 'imageData' is not base64") from None
        return decode_image(raw, f"{path}: imageData")
    rel = doc.get("imagePath")
    if not isinstance(rel, str) or not rel:
        raise LabelmeError(f"{path}: neither 'imageData' nor 'imagePath' names the image")
    img_path = (path.parent / rel.replace("\\", "/"))
    try:
        raw = img_path.read_bytes()
    except OSError:
        raise LabelmeError(f"{path}: image {img_path} (from 'imagePath') missing or unreadable") from None
    return decode_image(raw, str(img_path))


def _hallway(doc: dict, shapes: list, path: Path, map_: Any) -> int | None:
    found: list[tuple[int, str]] = []
    flags = doc.get("flags") or {}
    if not isinstance(flags, dict):
        raise LabelmeError(f"{path}: 'flags' is {type(flags).__name__}, expected an object")
    for name, value in flags.items():
        m = _HALLWAY_RE.match(str(name).strip().lower())
        if m and value is True:
            found.append((int(m.group(1)), f"flag {name!r}"))
        elif str(name).strip().lower() == "hallway" and value not in (None, False):
            if isinstance(value, bool) or not isinstance(value, int):
                raise LabelmeError(f"{path}: flag 'hallway' is {value!r}, expected a directed hallway ID")
            found.append((value, "flag 'hallway'"))
    for k, shape in enumerate(shapes):
        m = _HALLWAY_RE.match(str(shape.get("label", "")).strip().lower())
        if m:
            found.append((int(m.group(1)), f"shape {k} label {shape.get('label')!r}"))
    ids = {h for h, _ in found}
    if len(ids) > 1:
        raise LabelmeError(f"{path}: several hallways labelled ({', '.join(w for _, w in found)})")
    if not ids:
        return None
    hid, what = found[0]
    if map_ is not None and hid not in map_.directed:
        raise LabelmeError(f"{path}: {what}: hallway {hid} is not a directed ID of map {map_.name!r} "
                           f"({min(map_.directed)}..{max(map_.directed)})")
    if map_ is None and not 1 <= hid <= 63:
        raise LabelmeError(f"{path}: {what}: hallway {hid} out of range 1..63")
    return hid


def _intersection(doc: dict, path: Path) -> int | None:
    flags = {str(k).strip().lower(): v for k, v in (doc.get("flags") or {}).items()}
    for name in ("intersection", "no_intersection", "intersection_buffer"):
        if name in flags and not isinstance(flags[name], bool):
            raise LabelmeError(f"{path}: flag {name!r} is {flags[name]!r}, expected true or false")
    yes, no, buffer = flags.get("intersection"), flags.get("no_intersection"), flags.get("intersection_buffer")
    if yes is True and (no is True or buffer is True):
        raise LabelmeError(f"{path}: flags 'intersection' and "
                           f"{'no_intersection' if no else 'intersection_buffer'} are both true")
    if buffer is True:
        return None
    if yes is True:
        return 1
    if no is True or yes is False:
        return 0
    return None


def convert_dense(doc: Any, path: str | Path, map_: Any = None) -> tuple[np.ndarray, dict, dict, EncodedDense | None]:
    """One parsed LabelMe document -> (rgb 640x360, labels dict, meta, dense labels or None)."""
    import cv2

    path = Path(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("shapes", []), list):
        raise LabelmeError(f"{path}: not a LabelMe file (expected an object with a 'shapes' list)")
    shapes = doc.get("shapes") or []
    rgb = _load_rgb(doc, path)
    h0, w0 = rgb.shape[:2]
    if abs((w0 / h0) / (WIDTH / HEIGHT) - 1.0) > ASPECT_TOLERANCE:
        raise LabelmeError(f"{path}: image is {w0}x{h0}, expected a 16:9 frame (it is resized to {WIDTH}x{HEIGHT})")
    for key, actual in (("imageWidth", w0), ("imageHeight", h0)):
        if isinstance(doc.get(key), int) and doc[key] != actual:
            raise LabelmeError(f"{path}: '{key}' is {doc[key]} but the image is {w0}x{h0}")
    sx, sy = WIDTH / w0, HEIGHT / h0
    if (w0, h0) != (WIDTH, HEIGHT):
        rgb = cv2.resize(rgb, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)

    free, cut, goals = [], [], []
    areas: list[tuple[str, np.ndarray]] = []  # (class or _CUT, polygon at 640x360), in file order
    for k, shape in enumerate(shapes):
        if not isinstance(shape, dict):
            raise LabelmeError(f"{path}: shape {k} is {type(shape).__name__}, expected an object")
        label = str(shape.get("label", "")).strip().lower()
        where = f"{path}: shape {k} ({shape.get('label')!r})"
        cls = "floor" if label in DRIVEABLE_LABELS else ALIASES.get(label, label)
        if label in DRIVEABLE_LABELS or label in EXCLUDE_LABELS or cls in CLASS_ID:
            poly = snap_to_border(_area_polygon(shape, where) * (sx, sy))
            areas.append((cls if cls in CLASS_ID else _CUT, poly))
        if label in DRIVEABLE_LABELS:
            free.append(poly)
        elif label in EXCLUDE_LABELS:
            cut.append(poly)
        elif label in GOAL_LABELS:
            pts = _shape_points(shape, where)
            if (shape.get("shape_type") or "point") != "point" or len(pts) != 1:
                raise LabelmeError(f"{where}: the goal must be a single point, got "
                                   f"{shape.get('shape_type')!r} with {len(pts)} points")
            goals.append(pts[0])
    if len(goals) > 1:
        raise LabelmeError(f"{path}: {len(goals)} points labelled 'goal', expected one")

    segmented = any(ALIASES.get(lab, lab) in CLASS_ID and lab not in DRIVEABLE_LABELS | EXCLUDE_LABELS
                    for lab in (str(sh.get("label", "")).strip().lower() for sh in shapes))
    dense, driveable = None, None
    if segmented:
        classes, objects = class_map(areas, WIDTH, HEIGHT)
        dense = encode_dense(classes=classes, objects=objects)
        if any(cls == "floor" for cls, _ in areas):
            driveable = driveable_from_mask(walkable_mask(classes))
    elif free:
        mask = polygon_mask(free, WIDTH, HEIGHT)
        if cut:
            mask &= ~polygon_mask(cut, WIDTH, HEIGHT)
        driveable = driveable_from_mask(mask)
    goal = None
    if goals:
        gx, gy = goals[0][0] / w0, goals[0][1] / h0
        if not (-0.001 <= gx <= 1.001 and -0.001 <= gy <= 1.001):
            raise LabelmeError(f"{path}: goal point ({goals[0][0]:g}, {goals[0][1]:g}) lies outside the "
                               f"{w0}x{h0} image")
        goal = [min(max(gx, 0.0), 1.0), min(max(gy, 0.0), 1.0)]
    labels = {"hallway": _hallway(doc, shapes, path, map_), "driveable": driveable,
              "intersection": _intersection(doc, path), "goal": goal}
    meta = {"source": "labelme", "file": path.name, "original_size": [w0, h0]}
    return rgb, labels, meta, dense


def convert(doc: Any, path: str | Path, map_: Any = None) -> tuple[np.ndarray, dict, dict]:
    """One parsed LabelMe document -> (rgb 640x360, labels dict, meta)."""
    return convert_dense(doc, path, map_)[:3]


def class_map(areas: Iterable[tuple[str, np.ndarray]], width: int = WIDTH,
              height: int = HEIGHT) -> tuple[np.ndarray, list[dict]]:
    """(uint8 class map, object boxes) of (class name or "exclude", polygon) areas (module docstring)."""
    areas = list(areas)
    classes = np.full((height, width), SEG_UNLABELLED, np.uint8)
    objects = []
    order = sorted((k for k, (cls, _) in enumerate(areas) if cls != _CUT), key=lambda k: (_RANK[areas[k][0]], k))
    for k in order:
        cls, poly = areas[k]
        mask = polygon_mask([poly], width, height)
        classes[mask] = CLASS_ID[cls]
        if cls in OBJECT_CLASSES and mask.any():
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            objects.append({"class": cls, "box": [int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1],
                            "pixels": int(mask.sum())})
    cuts = [poly for cls, poly in areas if cls == _CUT]
    if cuts:
        classes[polygon_mask(cuts, width, height) & walkable_mask(classes)] = SEG_UNLABELLED
    return classes, objects


def read_labelme(path: str | Path) -> Any:
    """The parsed JSON of one LabelMe file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise LabelmeError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise LabelmeError(f"{path}: not UTF-8 JSON") from None
    except json.JSONDecodeError as exc:
        raise LabelmeError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    return doc


def convert_file(path: str | Path, map_: Any = None) -> tuple[np.ndarray, dict, dict]:
    """Read and convert one LabelMe JSON file."""
    return convert(read_labelme(path), path, map_)


def collect_inputs(inputs: Iterable[str | Path]) -> list[Path]:
    """The .json files named, and those inside named folders (recursively), sorted, without duplicates."""
    files: list[Path] = []
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            found = sorted(p for p in item.rglob("*.json") if p.is_file())
            if not found:
                raise LabelmeError(f"{item}: folder has no .json files")
            files.extend(found)
        elif item.is_file():
            files.append(item)
        else:
            raise LabelmeError(f"{item}: no such file or folder")
    seen, out = set(), []
    for f in files:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            out.append(f)
    return out


def import_labelme(inputs: Iterable[str | Path], out: str | Path, map_path: str | Path | None = None,
                   overwrite: bool = False, camera: Any = None) -> tuple[Path, int]:
    """Convert LabelMe files into a dataset at ``out``; returns (folder, frames).

    Strict: the first bad file aborts the import (nothing is written to
    ``out``), so a dataset never silently lacks frames.
    """
    from hallnav.shared.camera import CameraModel
    from hallnav.shared.mapfile import load_map

    map_ = load_map(map_path) if map_path is not None else None
    files = collect_inputs(inputs)
    writer = DatasetWriter(out, camera=camera or CameraModel(), map=map_, source="labelme", overwrite=overwrite)
    try:
        with writer:
            for f in files:
                rgb, labels, meta, dense = convert_dense(read_labelme(f), f, map_)
                writer.add(rgb, labels, meta, dense=dense)
    except Exception:
        shutil.rmtree(writer.partial, ignore_errors=True)
        raise
    return Path(out), len(files)
