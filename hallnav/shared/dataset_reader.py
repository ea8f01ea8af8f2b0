"""Reading a dataset: ``read_dataset`` loads a complete folder, strictly, into a ``Dataset``.

The one reader of hallnav's dataset format (dataset.py describes the folder):
a folder without a manifest (its writer did not finish), a manifest of another
format, or a labels.jsonl record that breaks the format is refused with one
``DatasetError`` line naming the file, line and field. ``iter_label_arrays``
turns the records into dense arrays for quick analysis. A frame's optional
class map, depth and boxes (dataset_dense.py) are read only when asked for
(``Dataset.load_classes``, ``load_walkable``, ``load_depth``, ``objects``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.contract import NUM_COLUMNS, TASKS
from hallnav.shared.dataset import (
    FORMAT,
    LABELS,
    MANIFEST,
    PARTIAL_SUFFIX,
    SOURCES,
    VERSION,
    DatasetError,
    _is_int,
    load_image_file,
    validate_record,
)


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

    def dense(self, i: int) -> dict[str, Any] | None:
        """Frame ``i``'s ``dense`` field (dataset_dense.py), or None when it has none."""
        return self.records[i].get("dense")

    def load_classes(self, i: int, frame_size: bool = False) -> np.ndarray | None:
        """Frame ``i``'s uint8 class map (IDs of contract.SEG_CLASSES), None when it has none; at its stored
        size, or with ``frame_size`` repeated up to 640x360."""
        from hallnav.shared.dataset_dense import decode_classes, to_frame_size

        classes = self._dense_file(i, "classes", decode_classes)
        return to_frame_size(classes) if classes is not None and frame_size else classes

    def load_walkable(self, i: int, frame_size: bool = False) -> np.ndarray | None:
        """Frame ``i``'s walkable mask (bool, from its class map), None when it has no class map."""
        from hallnav.shared.dataset_dense import walkable_mask

        classes = self.load_classes(i, frame_size)
        return walkable_mask(classes) if classes is not None else None

    def load_depth(self, i: int, frame_size: bool = False) -> np.ndarray | None:
        """Frame ``i``'s depth in metres (float32, NaN where none), None when it has none."""
        from hallnav.shared.dataset_dense import decode_depth, to_frame_size

        depth = self._dense_file(i, "depth", decode_depth)
        return to_frame_size(depth) if depth is not None and frame_size else depth

    def objects(self, i: int) -> list[dict[str, Any]]:
        """Frame ``i``'s object boxes (dataset_dense.py); empty when it has none."""
        return list((self.dense(i) or {}).get("objects") or [])

    def _dense_file(self, i: int, key: str, decode: Any) -> np.ndarray | None:
        name = (self.dense(i) or {}).get(key)
        if name is None:
            return None
        path = self.root / name
        try:
            data = path.read_bytes()
        except OSError:
            raise DatasetError(f"{path}: {key} file of frame {i} missing or unreadable") from None
        return decode(data, str(path))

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
    count: Any = manifest.get("count")
    if not _is_int(count) or count < 0:
        raise DatasetError(f"{path}: field 'count' is {count!r}, expected a frame count >= 0")
    if manifest.get("source") not in SOURCES:
        raise DatasetError(f"{path}: field 'source' is {manifest.get('source')!r}, "
                           f"expected one of {', '.join(SOURCES)}")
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
    records: list[dict[str, Any]] = []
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
