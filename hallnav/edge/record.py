"""``hallnav edge --record DIR``: frames with what the robot predicted and did, as a dataset.

The folder is hallnav's dataset format (hallnav.shared.dataset), written
atomically (``DIR.partial`` renamed to ``DIR`` on a clean stop). Real camera
frames carry no labels (label them later, e.g. with LabelMe and ``hallnav
dataset import``); sim frames carry the simulator's. Every record has the
network's ``prediction`` and the ``command`` that left the loop, so a recorded
run can be replayed and audited.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


class Recorder:
    def __init__(self, root: str | Path, map_, camera_model, robot: str, every: int = 1) -> None:
        from hallnav.shared.dataset_writer import DatasetWriter

        self.writer = DatasetWriter(root, camera=camera_model, map=map_, source="recorded",
                                    extra={"robot": robot})
        self.writer.open()
        self.every = max(1, int(every))
        self.seen = 0
        self.root = Path(root)

    def add(self, frame, perceived, command: tuple[float, float], mode: str) -> None:
        self.seen += 1
        if (self.seen - 1) % self.every:
            return
        labels = None
        if frame.labels is not None:
            lab = frame.labels
            drive = getattr(lab, "driveable", None)
            labels = {"hallway": getattr(lab, "hallway", None),
                      "driveable": None if drive is None else [float(x) for x in np.asarray(drive)],
                      "intersection": getattr(lab, "intersection", None),
                      "goal": None if getattr(lab, "goal", None) is None else [float(g) for g in lab.goal]}
        prediction = None
        if perceived is not None:
            prediction = {"seq": perceived.seq, "hallway": perceived.hallway, "conf": round(perceived.hallway_conf, 4),
                          "hallway_filtered": perceived.hallway_filtered,
                          "driveable": [round(float(x), 4) for x in perceived.driveable],
                          "intersection": round(perceived.intersection, 4),
                          "goal": [round(float(g), 4) for g in perceived.goal],
                          "infer_ms": round(perceived.infer_ms, 2)}
        pose = None
        if frame.pose is not None:
            pose = {"x": float(frame.pose[0]), "y": float(frame.pose[1]), "theta": float(frame.pose[2])}
        self.writer.add(frame.rgb, labels, meta={"t_capture_ns": frame.t_capture_ns}, pose=pose,
                        prediction=prediction, command={"v": round(command[0], 4), "w": round(command[1], 4),
                                                        "mode": mode})

    def close(self) -> Path:
        return self.writer.close()
