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
         "prediction": {...}, "command": {...}}   optional: what the robot saw and did (recordings);
                                             prediction uses the Prediction message's names
                                             (hallway, hallway_conf, hallway_filtered,
                                             driveable, intersection, goal)
    DIR/manifest.json       {"format": "hallnav-dataset", "version": 1, "map", "map_hash",
                             "camera": CameraModel.to_dict(), "seed", "count",
                             "counts": {task: labelled frames}, "per_hallway": {"7": n},
                             "source": "sim" | "recorded" | "labelme", "created", ...}

A null label means "not labelled for that task": the frame still trains the
other tasks. ``DatasetWriter`` writes into ``DIR.partial`` and renames it to
``DIR`` only when it is closed without an error, after writing the manifest
last, so a crash never leaves a folder that looks complete; ``read_dataset``
refuses a folder without a manifest or whose manifest disagrees with its
labels, with one line naming the fault.

Pure: numpy and the standard library; OpenCV is imported only to encode and
decode JPEG.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH, NUM_COLUMNS, TASKS

FORMAT = "hallnav-dataset"
VERSION = 1
WIDTH, HEIGHT = INPUT_WIDTH, INPUT_HEIGHT
JPEG_QUALITY = 95
SOURCES = ("sim", "recorded", "labelme")
OPTIONAL_FIELDS = ("pose", "meta", "prediction", "command")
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


# ------------------------------------------------------------------ writer


def _json_line(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _created_stamp() -> str:
    """UTC time of writing; SOURCE_DATE_EPOCH (the reproducible-builds convention) pins it."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    t = float(epoch) if epoch and epoch.strip().isdigit() else time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _jsonable(v: Any) -> Any:
    """Numpy scalars/arrays and dataclass-free nested containers as plain JSON values."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class DatasetWriter:
    """Writes a dataset atomically: everything goes to ``DIR.partial``, renamed on success.

    Usage::

        with DatasetWriter(out, map=m, camera=cam, seed=3, source="sim") as w:
            w.add(rgb, {"hallway": 7, "driveable": d, "intersection": None, "goal": (0.5, 0.4)},
                  meta={"lighting": "dusk"})

    An exception inside the ``with`` leaves ``DIR.partial`` (for a post-mortem)
    and no ``DIR``. An existing ``DIR`` is refused unless ``overwrite``; a stale
    ``DIR.partial`` from a crashed run is replaced.
    """

    def __init__(self, root: str | Path, *, camera: Any = None, map: Any = None,
                 map_name: str | None = None, map_hash: str | None = None,
                 seed: int | None = None, source: str = "sim", overwrite: bool = False,
                 extra: Mapping[str, Any] | None = None):
        if source not in SOURCES:
            raise DatasetError(f"dataset source {source!r} unknown (expected: {', '.join(SOURCES)})")
        self.root = Path(root)
        self.partial = self.root.with_name(self.root.name + PARTIAL_SUFFIX)
        if self.root.exists() and not overwrite:
            raise DatasetError(f"{self.root}: already exists (remove it or pass --overwrite)")
        if self.root.exists() and not self.root.is_dir():
            raise DatasetError(f"{self.root}: exists and is not a folder")
        if map is not None:
            map_name = map_name or map.name
            map_hash = map_hash or map.hash
        if camera is not None and hasattr(camera, "to_dict"):
            camera = camera.to_dict()
        self.overwrite = overwrite
        self.header = {"map": map_name, "map_hash": map_hash, "camera": camera, "seed": seed, "source": source}
        self.extra = dict(extra or {})
        self.count = 0
        self.counts = Counter({t: 0 for t in TASKS})
        self.per_hallway: Counter = Counter()
        self._labels = None
        self._closed = False

    # -- lifecycle

    def open(self) -> "DatasetWriter":
        if self.partial.exists():
            shutil.rmtree(self.partial)
        (self.partial / IMAGES).mkdir(parents=True)
        self._labels = open(self.partial / LABELS, "w", encoding="ascii", newline="\n")
        return self

    def __enter__(self) -> "DatasetWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """Stop writing and leave ``DIR.partial`` as it is (never renamed)."""
        if self._labels is not None:
            self._labels.close()
            self._labels = None
        self._closed = True

    def close(self) -> Path:
        """Write the manifest, then rename ``DIR.partial`` to ``DIR``; returns ``DIR``."""
        if self._closed:
            return self.root
        if self._labels is None:
            raise DatasetError("DatasetWriter.close() before open()")
        self._labels.flush()
        os.fsync(self._labels.fileno())
        self._labels.close()
        self._labels = None
        manifest = self.manifest()
        tmp = self.partial / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
        os.replace(tmp, self.partial / MANIFEST)
        if self.root.exists():
            old = self.root.with_name(self.root.name + ".old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(self.root, old)
            os.replace(self.partial, self.root)
            shutil.rmtree(old)
        else:
            os.replace(self.partial, self.root)
        self._closed = True
        return self.root

    def manifest(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            **self.header,
            "count": self.count,
            "counts": {t: self.counts[t] for t in TASKS},
            "per_hallway": {str(k): self.per_hallway[k] for k in sorted(self.per_hallway)},
            "created": _created_stamp(),
            **_jsonable(self.extra),
        }

    # -- frames

    def add(self, rgb: np.ndarray, labels: Mapping[str, Any] | None = None,
            meta: Mapping[str, Any] | None = None, **optional: Any) -> int:
        """Append one frame (RGB uint8 640x360) with its labels; returns its index.

        ``optional`` takes ``pose``, ``prediction`` and ``command`` (recordings).
        """
        return self.add_encoded(encode_jpeg(rgb), labels, meta, **optional)

    def add_encoded(self, jpeg: bytes, labels: Mapping[str, Any] | None = None,
                    meta: Mapping[str, Any] | None = None, **optional: Any) -> int:
        """Like ``add`` for a frame already JPEG-encoded (e.g. by a worker process)."""
        if self._labels is None:
            raise DatasetError("DatasetWriter.add() outside its 'with' block")
        unknown = sorted(set(optional) - set(OPTIONAL_FIELDS))
        if unknown:
            raise DatasetError(f"unknown record field {unknown[0]!r} (expected: {', '.join(OPTIONAL_FIELDS)})")
        index = self.count
        rec: dict[str, Any] = {"index": index, "image": image_name(index), **normalise_labels(labels)}
        for name in ("pose", "prediction", "command"):
            if optional.get(name) is not None:
                rec[name] = _jsonable(dict(optional[name]))
        if meta:
            rec["meta"] = _jsonable(dict(meta))
        line = _json_line(rec)  # before writing anything: a bad record leaves no orphan image
        (self.partial / rec["image"]).write_bytes(jpeg)
        self._labels.write(line + "\n")
        self.count += 1
        for t in TASKS:
            self.counts[t] += rec[t] is not None
        if rec["hallway"] is not None:
            self.per_hallway[rec["hallway"]] += 1
        return index


# ------------------------------------------------------------------ reader


@dataclass
class Dataset:
    """A complete dataset: its manifest and its records in index order."""

    root: Path
    manifest: dict[str, Any]
    records: list[dict[str, Any]]

    def __len__(self) -> int:
        return len(self.records)

    def load_image(self, i: int) -> np.ndarray:
        """Frame ``i`` as (360, 640, 3) uint8 RGB."""
        return load_image_file(self.root / self.records[i]["image"])

    @property
    def camera(self) -> Any:
        from hallnav.shared.camera import CameraModel

        cam = self.manifest.get("camera")
        return CameraModel.from_dict(cam) if cam else CameraModel()


def _read_manifest(root: Path) -> dict[str, Any]:
    if not root.is_dir():
        partial = root.with_name(root.name + PARTIAL_SUFFIX)
        if partial.is_dir():
            raise DatasetError(f"{root}: incomplete dataset (only {partial.name} exists: its writer did not finish)")
        raise DatasetError(f"{root}: dataset folder not found")
    path = root / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{root}: no {MANIFEST}: not a dataset, or its writer did not finish")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise DatasetError(f"{path}: expected format {FORMAT!r} version {VERSION}, "
                           f"got {manifest.get('format')!r} version {manifest.get('version')!r}")
    count = manifest.get("count")
    if not _is_int(count) or count < 0:
        raise DatasetError(f"{path}: field 'count' is {count!r}, expected a frame count >= 0")
    if manifest.get("source") not in SOURCES:
        raise DatasetError(f"{path}: field 'source' is {manifest.get('source')!r}, expected one of {', '.join(SOURCES)}")
    return manifest


def read_dataset(root: str | Path) -> Dataset:
    """Read a complete dataset; raises ``DatasetError`` with one line naming the fault."""
    root = Path(root)
    manifest = _read_manifest(root)
    path = root / LABELS
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        raise DatasetError(f"{path}: cannot read labels") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not UTF-8 text") from None
    records = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{n}"
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{where}: not valid JSON ({exc.msg})") from None
        validate_record(rec, len(records), where)
        records.append(rec)
    if len(records) != manifest["count"]:
        raise DatasetError(f"{root}: manifest says {manifest['count']} frames but {LABELS} has {len(records)}")
    return Dataset(root, manifest, records)


# ----------------------------------------------------------- check + summary


@dataclass
class Summary:
    """What ``hallnav dataset check`` reports about a valid dataset."""

    count: int
    counts: dict[str, int]
    intersection: dict[str, int]  # positive / negative / unlabelled
    per_hallway: dict[int, dict[str, int]]  # hallway -> frames, pos, neg, unl, driveable, goal, pedestrians
    unlabelled_hallway: int
    sources: dict[str, int]
    manifest: dict[str, Any] = field(default_factory=dict)
    driveable_mean: float | None = None


def summarise(ds: Dataset) -> Summary:
    """Label coverage and class balance of a dataset (no image decoding)."""
    counts = {t: sum(r[t] is not None for r in ds.records) for t in TASKS}
    inter = Counter()
    per: dict[int, Counter] = {}
    sources: Counter = Counter()
    drive_vals = []
    unl_h = 0
    for r in ds.records:
        key = {1: "positive", 0: "negative", None: "unlabelled"}[r["intersection"]]
        inter[key] += 1
        meta = r.get("meta") or {}
        sources[str(meta.get("source", ds.manifest.get("source")))] += 1
        if r["driveable"] is not None:
            drive_vals.append(float(np.mean(r["driveable"])))
        if r["hallway"] is None:
            unl_h += 1
            continue
        c = per.setdefault(r["hallway"], Counter())
        c["frames"] += 1
        c[key] += 1
        c["driveable"] += r["driveable"] is not None
        c["goal"] += r["goal"] is not None
        c["pedestrians"] += bool(meta.get("pedestrians"))
    return Summary(
        count=len(ds), counts=counts,
        intersection={k: inter[k] for k in ("positive", "negative", "unlabelled")},
        per_hallway={h: dict(per[h]) for h in sorted(per)}, unlabelled_hallway=unl_h,
        sources=dict(sources), manifest=ds.manifest,
        driveable_mean=float(np.mean(drive_vals)) if drive_vals else None)


def check_dataset(root: str | Path, images: bool = True, map_: Any = None) -> Summary:
    """Validate everything (records, manifest tallies, image files) and summarise.

    With ``images`` every JPEG is decoded and its size checked (about 2 ms a
    frame). With ``map_`` (a ``Map``) the dataset must have been made for that
    map (same hash) and every hallway label must be one of its directed IDs.
    Raises ``DatasetError`` naming the first bad record or field.
    """
    ds = read_dataset(root)
    s = summarise(ds)
    mpath = ds.root / MANIFEST
    if map_ is not None:
        if ds.manifest.get("map_hash") not in (None, map_.hash):
            raise DatasetError(f"{mpath}: made for map {ds.manifest.get('map')!r} ({ds.manifest.get('map_hash')}), "
                               f"not {map_.name!r} ({map_.hash})")
        for i, r in enumerate(ds.records):
            if r["hallway"] is not None and r["hallway"] not in map_.directed:
                raise DatasetError(f"{ds.root / LABELS}:{i + 1}: field 'hallway' is {r['hallway']}, "
                                   f"not a directed hallway of map {map_.name!r}")
    mc = ds.manifest.get("counts")
    if mc is not None:
        if not isinstance(mc, dict):
            raise DatasetError(f"{mpath}: field 'counts' is {type(mc).__name__}, expected an object")
        for t in TASKS:
            if mc.get(t) != s.counts[t]:
                raise DatasetError(f"{mpath}: counts.{t} is {mc.get(t)!r} but {s.counts[t]} frames have that label")
    ph = ds.manifest.get("per_hallway")
    if ph is not None:
        actual = {str(h): c["frames"] for h, c in s.per_hallway.items()}
        if not isinstance(ph, dict) or {str(k): v for k, v in ph.items()} != actual:
            diff = sorted(set(actual) ^ set(ph or {}) | {k for k in actual if ph.get(k) != actual[k]}, key=str)
            raise DatasetError(f"{mpath}: per_hallway disagrees with the labels (hallway {diff[0] if diff else '?'})")
    cam = ds.manifest.get("camera")
    if cam is not None:
        from hallnav.shared.camera import CameraModel

        try:
            CameraModel.from_dict(cam)
        except (ValueError, TypeError) as exc:
            raise DatasetError(f"{mpath}: field 'camera': {exc}") from None
    seen = set()
    for i, r in enumerate(ds.records):
        if r["image"] in seen:
            raise DatasetError(f"{ds.root / LABELS}:{i + 1}: field 'image' {r['image']!r} used by an earlier frame")
        seen.add(r["image"])
        path = ds.root / r["image"]
        if images:
            try:
                ds.load_image(i)
            except DatasetError as exc:
                raise DatasetError(f"{ds.root / LABELS}:{i + 1}: field 'image': {exc}") from None
        elif not path.is_file():
            raise DatasetError(f"{ds.root / LABELS}:{i + 1}: field 'image': {path} missing")
    return s


def format_summary(s: Summary) -> str:
    """Human-readable report: coverage, intersection classes, a per-hallway table."""
    m = s.manifest
    lines = [
        f"dataset: {s.count} frames, source {m.get('source')}, map {m.get('map')} ({m.get('map_hash')}), "
        f"seed {m.get('seed')}, created {m.get('created')}",
        "labels:  " + ", ".join(f"{t} {s.counts[t]} ({_pct(s.counts[t], s.count)})" for t in TASKS),
        f"intersection: {s.intersection['positive']} positive, {s.intersection['negative']} negative, "
        f"{s.intersection['unlabelled']} unlabelled (buffer)",
    ]
    if s.driveable_mean is not None:
        lines.append(f"driveable: mean boundary at {s.driveable_mean:.2f} of the image height")
    if s.unlabelled_hallway:
        lines.append(f"frames without a hallway label: {s.unlabelled_hallway}")
    if s.per_hallway:
        lines.append("")
        header = f"{'hallway':>7} {'frames':>6} {'int+':>5} {'int-':>5} {'int?':>5} {'drive':>5} {'goal':>5} {'peds':>5}"
        lines.append(header)
        for h, c in s.per_hallway.items():
            lines.append(f"{h:>7} {c.get('frames', 0):>6} {c.get('positive', 0):>5} {c.get('negative', 0):>5} "
                         f"{c.get('unlabelled', 0):>5} {c.get('driveable', 0):>5} {c.get('goal', 0):>5} "
                         f"{c.get('pedestrians', 0):>5}")
        frames = [c.get("frames", 0) for c in s.per_hallway.values()]
        lines.append(f"balance: {len(frames)} hallways, {min(frames)}..{max(frames)} frames each"
                     + (" (frames without a hallway label are not in the table)" if s.unlabelled_hallway else ""))
    return "\n".join(lines)


def _pct(n: int, total: int) -> str:
    return f"{100.0 * n / total:.0f}%" if total else "-"


def iter_label_arrays(ds: Dataset, tasks: Iterable[str] = TASKS) -> dict[str, np.ndarray]:
    """Dense arrays of the labels, NaN (or -1 for hallway) where unlabelled; for quick analysis."""
    n = len(ds)
    out: dict[str, np.ndarray] = {}
    for t in tasks:
        if t == "hallway":
            out[t] = np.array([r[t] if r[t] is not None else -1 for r in ds.records], np.int64)
        elif t == "driveable":
            out[t] = np.array([r[t] if r[t] is not None else [np.nan] * NUM_COLUMNS for r in ds.records],
                              np.float32).reshape(n, NUM_COLUMNS)
        elif t == "intersection":
            out[t] = np.array([r[t] if r[t] is not None else np.nan for r in ds.records], np.float32)
        elif t == "goal":
            out[t] = np.array([r[t] if r[t] is not None else [np.nan, np.nan] for r in ds.records],
                              np.float32).reshape(n, 2)
    return out
