"""Writing a dataset: ``DatasetWriter`` puts frames and labels into ``DIR.partial`` and renames it.

The writer of hallnav's dataset format (dataset.py describes the folder): every
frame's JPEG and labels.jsonl line go into ``DIR.partial``; closing it without an
error writes the manifest last and renames the folder to ``DIR``, so a crash
never leaves a folder that looks complete. The simulator, the LabelMe importer
and the edge's ``--record DIR`` all write through it; a frame's optional dense
labels (dataset_dense.py) go to ``DIR/dense/``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from hallnav.shared.contract import TASKS
from hallnav.shared.dataset import (
    FORMAT,
    IMAGES,
    LABELS,
    MANIFEST,
    OPTIONAL_FIELDS,
    PARTIAL_SUFFIX,
    SOURCES,
    VERSION,
    DatasetError,
    encode_jpeg,
    image_name,
    normalise_labels,
)
from hallnav.shared.dataset_dense import DENSE, EncodedDense, class_names_table, dense_file_names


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
        self.dense_frames = 0  # frames with dense labels, and their objects: the manifest's "dense" tallies
        self.dense_objects = 0
        self._labels: TextIO | None = None
        self._closed = False

    # -- lifecycle

    def open(self) -> DatasetWriter:
        if self.partial.exists():
            shutil.rmtree(self.partial)
        (self.partial / IMAGES).mkdir(parents=True)
        self._labels = open(self.partial / LABELS, "w", encoding="ascii", newline="\n")
        return self

    def __enter__(self) -> DatasetWriter:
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
            **({DENSE: {**class_names_table(), "frames": self.dense_frames, "objects": self.dense_objects}}
               if self.dense_frames else {}),
        }

    # -- frames

    def add(self, rgb: np.ndarray, labels: Mapping[str, Any] | None = None,
            meta: Mapping[str, Any] | None = None, **optional: Any) -> int:
        """Append one frame (RGB uint8 640x360) with its labels; returns its index.

        ``optional`` takes ``pose``, ``prediction`` and ``command`` (recordings)
        and ``dense`` (an ``EncodedDense`` of dataset_dense.py).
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
        files = self._dense_fields(rec, index, optional.get("dense"))
        line = _json_line(rec)  # before writing anything: a bad record leaves no orphan image
        (self.partial / rec["image"]).write_bytes(jpeg)
        for name, data in files.items():
            (self.partial / name).write_bytes(data)
        self._labels.write(line + "\n")
        self.count += 1
        for t in TASKS:
            self.counts[t] += rec[t] is not None
        if rec["hallway"] is not None:
            self.per_hallway[rec["hallway"]] += 1
        return index

    def _dense_fields(self, rec: dict[str, Any], index: int, dense: Any) -> dict[str, bytes]:
        """Put a frame's dense labels into ``rec``; returns the files to write (name -> bytes)."""
        if dense is None:
            return {}
        if not isinstance(dense, EncodedDense):
            raise DatasetError(f"record field 'dense' is {type(dense).__name__}, expected an EncodedDense "
                               f"(hallnav.shared.dataset_dense.encode_dense)")
        names = dense_file_names(index)
        files: dict[str, bytes] = {}
        field: dict[str, Any] = {}
        for key, data in (("classes", dense.classes_png), ("depth", dense.depth_png)):
            if data is not None:
                field[key] = names[key]
                files[names[key]] = data
        if dense.objects is not None:
            field["objects"] = dense.objects
        if not field:
            return {}
        if files:
            (self.partial / DENSE).mkdir(exist_ok=True)
        rec[DENSE] = field
        self.dense_frames += 1
        self.dense_objects += len(dense.objects or ())
        return files
