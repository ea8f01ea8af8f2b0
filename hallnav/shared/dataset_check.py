"""Checking a dataset: ``check_dataset`` validates a whole folder and ``format_summary`` reports it.

What ``hallnav dataset check`` runs: everything ``read_dataset`` checks, plus
the manifest's tallies against the labels, every image file (decoded, with
``images``), the optional dense labels' files and manifest tallies
(dataset_dense.py), and, given the map, that the dataset was made for it. The
``Summary`` it returns (label coverage, intersection classes, per-hallway
balance) is what the command prints.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.contract import TASKS
from hallnav.shared.dataset import LABELS, MANIFEST, DatasetError
from hallnav.shared.dataset_reader import Dataset, read_dataset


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
    inter: Counter = Counter()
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
    _check_dense_tallies(ds)
    seen = set()
    for i, r in enumerate(ds.records):
        if r.get("dense"):
            _check_dense_files(ds, i, images)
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


def _check_dense_tallies(ds: Dataset) -> None:
    """The manifest's ``dense`` section (dataset_dense.py) against the records; absent when no frame has any."""
    from hallnav.shared.dataset_dense import DENSE, class_names_table

    mpath = ds.root / MANIFEST
    frames = sum(1 for r in ds.records if r.get(DENSE))
    objects = sum(len(r[DENSE].get("objects") or ()) for r in ds.records if r.get(DENSE))
    md = ds.manifest.get(DENSE)
    if md is None:
        if frames:
            raise DatasetError(f"{mpath}: no 'dense' section but {frames} frames have dense labels")
        return
    if not isinstance(md, dict):
        raise DatasetError(f"{mpath}: field 'dense' is {type(md).__name__}, expected an object")
    for key, want in class_names_table().items():
        if md.get(key) != want:
            raise DatasetError(f"{mpath}: dense.{key} is {md.get(key)!r}, expected {want!r} (this version's classes)")
    for key, actual in (("frames", frames), ("objects", objects)):
        if md.get(key) != actual:
            raise DatasetError(f"{mpath}: dense.{key} is {md.get(key)!r} but the labels have {actual}")


def _check_dense_files(ds: Dataset, i: int, decode: bool) -> None:
    """Frame ``i``'s class map and depth files exist (and, with ``decode``, decode to a valid size)."""
    where = f"{ds.root / LABELS}:{i + 1}"
    dense = ds.records[i]["dense"]
    for key in ("classes", "depth"):
        if dense.get(key) is None:
            continue
        if decode:
            try:
                ds.load_classes(i) if key == "classes" else ds.load_depth(i)
            except DatasetError as exc:
                raise DatasetError(f"{where}: field 'dense.{key}': {exc}") from None
        elif not (ds.root / dense[key]).is_file():
            raise DatasetError(f"{where}: field 'dense.{key}': {ds.root / dense[key]} missing")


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
    dense = m.get("dense")
    if isinstance(dense, dict):
        lines.append(f"dense labels: {dense.get('frames')} frames ({_pct(dense.get('frames') or 0, s.count)}), "
                     f"{dense.get('objects')} object boxes; classes {', '.join(map(str, dense.get('classes') or []))}")
    if s.unlabelled_hallway:
        lines.append(f"frames without a hallway label: {s.unlabelled_hallway}")
    if s.per_hallway:
        lines.append("")
        header = (f"{'hallway':>7} {'frames':>6} {'int+':>5} {'int-':>5} {'int?':>5} {'drive':>5} {'goal':>5} "
                  f"{'peds':>5}")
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
