"""Active learning (paper A §4.3): pick the frames four differently seeded models disagree on.

Usage:
    hallnav dataset select --models runs/s0/model.pt runs/s1/model.pt runs/s2/model.pt runs/s3/model.pt \\
        --data data/pool --k 200 --out data/pool/select.json

Each frame's score is the spread across the models of their outputs, per task:
the total variance of the hallway probability vector, the mean variance of the
64 driveable values, the variance of the intersection probability and the mean
variance of the goal coordinates. Every output lives on [0,1], so the four
standard deviations are summed as they are (a per-pool normalisation would
inflate a task the models all but agree on). The K highest-scoring frames are
the ones to label.
By default only frames with no label at all are candidates (``--all`` to rank
every frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hallnav.shared import atomic
from hallnav.shared.contract import TASKS
from hallnav.shared.modelfile import ModelError
from hallnav.training.checkpoint import load_model
from hallnav.training.data import open_dataset
from hallnav.training.evaluate import predict_dataset


def disagreement(outputs: list[tuple[np.ndarray, ...]]) -> dict[str, np.ndarray]:
    """Per-frame variance across models for each task (mean over that task's output dimensions)."""
    per_task = {}
    for k, task in enumerate(TASKS):
        stack = np.stack([np.asarray(o[k], np.float64).reshape(len(o[k]), -1) for o in outputs])  # (M,N,D)
        var = stack.var(axis=0)
        per_task[task] = var.sum(axis=1) if task == "hallway" else var.mean(axis=1)
    return per_task


def score(per_task: dict[str, np.ndarray]) -> np.ndarray:
    return sum(np.sqrt(v) for v in per_task.values())


def select(model_paths: list[str], data_dir: str | Path, k: int, include_labelled: bool = False) -> dict:
    if len(model_paths) < 2:
        raise ModelError(f"active learning needs at least 2 models (paper A uses 4), got {len(model_paths)}")
    data = open_dataset(data_dir)
    models = [load_model(p, expect_map_hash=data.map_hash) for p in model_paths]
    hashes = [m.meta.get("model_hash") for m in models]
    if len(set(hashes)) < len(hashes):
        raise ModelError(f"the models must differ (train them from different seeds); hashes {hashes}")
    labelled = np.zeros(len(data), bool)
    for m in data.labels.mask.values():
        labelled |= m
    candidates = np.arange(len(data)) if include_labelled else np.flatnonzero(~labelled)
    if len(candidates) == 0:
        raise ModelError(f"{data_dir}: every frame is already labelled; pass --all to rank them anyway")
    sub = _Subset(data, candidates)
    outputs = [predict_dataset(m, sub, label=f"model {i + 1}/{len(models)}") for i, m in enumerate(models)]
    per_task = disagreement(outputs)
    s = score(per_task)
    order = np.argsort(-s)[:k]
    return {"data": str(data_dir), "models": [str(p) for p in model_paths], "model_hashes": hashes,
            "candidates": int(len(candidates)), "k": int(min(k, len(candidates))),
            "selected": [{"index": int(candidates[i]), "image": data.images[candidates[i]], "score": float(s[i]),
                          "variance": {t: float(per_task[t][i]) for t in TASKS}} for i in order]}


class _Subset:
    """The frames of a dataset at ``idx``, with the same load_image interface."""

    def __init__(self, data, idx):
        self.data, self.idx = data, idx

    def __len__(self):
        return len(self.idx)

    def load_image(self, i):
        return self.data.load_image(int(self.idx[i]))


def write_selection(result: dict, out: str | Path) -> None:
    atomic.write_json(out, result)
