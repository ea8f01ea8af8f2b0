"""``hallnav dataset import-mcap REC.mcap -o DIR``: a robot's recording back into a labelled dataset.

Usage::

    hallnav edge --config /etc/hallnav/edge.yaml --record-mcap runs/today.mcap
    hallnav dataset import-mcap runs/today.mcap -o data/today
    hallnav dataset check data/today
    hallnav dataset select --models m0.pt m1.pt m2.pt m3.pt --data data/today --k 200 --out sel.json

Every frame of the recording (``/<r>/camera/image/compressed``, the JPEG bytes copied as they are)
becomes a dataset frame whose labels are what the robot predicted for it (``/<r>/prediction``,
matched by capture time): the filtered hallway (or the raw one when it was confident), the 64
driveable values, the intersection (1 above ``--intersection-high``, 0 below ``--intersection-low``,
unlabelled between) and the goal point. These are pseudo-labels for active learning: the full
prediction is kept in each record's ``prediction``, the command in ``command`` and the sim's true
pose, where there was one, in ``pose``; correct the labels (e.g. with LabelMe) before training on them.

The map and camera come from the recording's ``hallnav`` metadata. A file whose writer did not
finish (a crash: ``FILE.part``) is refused; ``--partial`` imports what it holds up to its last
complete chunk.
"""

from __future__ import annotations

import bisect
import json
from pathlib import Path
from typing import Any

from hallnav.shared.dataset import DatasetError
from hallnav.shared.mcaplog import McapFileError, McapInfo, read_mcap

HALLWAY_CONF = 0.6   # the edge's confidence gate: a raw hallway above it is a label too


def _labels(p: dict[str, Any], high: float, low: float) -> dict[str, Any]:
    hallway = p.get("hallway_filtered")
    if hallway is None and p.get("hallway_conf", 0.0) >= HALLWAY_CONF and 1 <= p.get("hallway", 0) <= 63:
        hallway = p["hallway"]
    pi = float(p.get("intersection", 0.0))
    intersection = 1 if pi >= high else 0 if pi <= low else None
    drive = p.get("driveable")
    return {"hallway": hallway, "intersection": intersection,
            "driveable": [min(1.0, max(0.0, float(d))) for d in drive] if drive else None,
            "goal": list(p["goal"]) if p.get("goal") else None}


def import_mcap(path: str | Path, out: str | Path, *, robot: str | None = None, partial: bool = False,
                overwrite: bool = False, high: float = 0.8, low: float = 0.2) -> tuple[Path, int]:
    """Write the dataset ``out`` from the recording ``path``; returns (folder, frames).
    Raises ``McapFileError`` / ``DatasetError`` with one line naming the file at fault."""
    from hallnav.shared.dataset_writer import DatasetWriter

    path = Path(path)
    if not 0.0 <= low < high <= 1.0:
        raise DatasetError(f"intersection thresholds: expected 0 <= low < high <= 1, got low {low}, high {high}")
    info = McapInfo()
    images: list[tuple[int, str, bytes]] = []        # (t, robot, jpeg)
    preds: dict[tuple[str, int], dict] = {}
    commands: dict[tuple[str, int], dict] = {}
    poses: dict[tuple[str, int], dict] = {}
    for m in read_mcap(path, partial=partial, info=info):
        parts = m.topic.strip("/").split("/")
        r = parts[0]
        if robot is not None and r != robot:
            continue
        what = "/".join(parts[1:])
        if what == "camera/image/compressed" and m.schema == "sensor_msgs/msg/CompressedImage":
            msg = m.value
            if str(msg.format).lower() not in ("jpeg", "jpg"):
                raise McapFileError(f"{path}: {m.topic}: image format {msg.format!r}, expected jpeg")
            images.append((m.log_time_ns, r, bytes(msg.data)))
        elif what == "prediction":
            preds[(r, m.log_time_ns)] = m.value
        elif what == "cmd_vel":
            tw = m.value.twist
            commands[(r, m.log_time_ns)] = {"v": round(float(tw.linear.x), 4), "w": round(float(tw.angular.z), 4)}
        elif what == "sim/pose":
            import math

            p = m.value.pose
            theta = 2.0 * math.atan2(float(p.orientation.z), float(p.orientation.w))
            poses[(r, m.log_time_ns)] = {"x": float(p.position.x), "y": float(p.position.y), "theta": theta}
    meta = info.metadata.get("hallnav")
    if meta is None:
        raise McapFileError(f"{path}: no 'hallnav' metadata: not a recording of hallnav edge --record-mcap")
    robots = sorted({r for _, r, _ in images})
    if not images:
        raise McapFileError(f"{path}: no camera images" + (f" of robot {robot!r}" if robot else ""))
    try:
        camera = json.loads(meta.get("camera", "null"))
    except json.JSONDecodeError:
        raise McapFileError(f"{path}: metadata 'camera' is not JSON") from None
    writer = DatasetWriter(out, camera=camera, map_name=meta.get("map"), map_hash=meta.get("map_hash"),
                           source="recorded", overwrite=overwrite,
                           extra={"robot": robots[0] if len(robots) == 1 else robots, "imported_from": str(path)})
    pred_times = {r: sorted(t for rr, t in preds if rr == r) for r in robots}
    with writer:
        for t, r, jpeg in sorted(images, key=lambda x: x[0]):
            p = preds.get((r, t)) or _nearest(preds, pred_times[r], r, t)
            labels = _labels(p, high, low) if p is not None else None
            writer.add_encoded(jpeg, labels, meta={"t_capture_ns": t, "robot": r}, prediction=p,
                               command=commands.get((r, t)), pose=poses.get((r, t)))
    return writer.root, writer.count


def _nearest(preds: dict, times: list[int], r: str, t: int, within_ns: int = 50_000_000) -> dict | None:
    """The prediction captured closest to ``t`` (within 50 ms): a recorder that stamps them apart."""
    i = bisect.bisect_left(times, t)
    best = min((times[j] for j in (i - 1, i) if 0 <= j < len(times)), key=lambda x: abs(x - t), default=None)
    return preds[(r, best)] if best is not None and abs(best - t) <= within_ns else None

