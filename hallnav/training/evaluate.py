"""Test a model on a dataset: paper A's four Table 1 errors and a per-hallway summary.

Usage:
    hallnav eval --model models/default.pt --data data/test
    hallnav eval --model models/default.pt --data data/test --json out/eval.json
    hallnav eval --model models/default.pt --data data/test --record     # store the figures in the model

The model runs through the edge runtime (hallnav.edge.inference), so what is
measured is what the robot runs. A model for another map than the dataset's
is refused. ``--record`` writes the errors into the .pt file's metadata
(``metrics.test``; the weights and their hash are unchanged), so the shipped
model says how it was tested and CI can check it has not regressed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hallnav.edge.inference import PerceptionModel
from hallnav.shared import atomic
from hallnav.shared.progress import Progress
from hallnav.training.checkpoint import load_model, read_checkpoint
from hallnav.training.data import Dataset, open_dataset
from hallnav.training.metrics import counts, format_errors, hallway_confusion, task_errors


def predict_dataset(model: PerceptionModel, data: Dataset, batch: int = 8,
                    label: str = "evaluating") -> tuple[np.ndarray, ...]:
    """All four outputs for every frame of ``data``, in dataset order."""
    outs: list[list[np.ndarray]] = [[], [], [], []]
    with Progress(len(data), label) as bar:
        for s in range(0, len(data), batch):
            idx = range(s, min(s + batch, len(data)))
            frames = np.stack([data.load_image(i) for i in idx])
            for acc, o in zip(outs, model.infer_batch(frames)):
                acc.append(np.asarray(o).reshape(len(idx), -1))
            bar.update(len(idx))
    probs, drive, inter, goal = (np.concatenate(o) for o in outs)
    return probs, drive, inter.reshape(-1), goal


def evaluate(model_path: str | Path, data_dir: str | Path, backend: str = "auto") -> dict:
    data = open_dataset(data_dir)
    model = load_model(model_path, backend=backend, expect_map_hash=data.map_hash)
    probs, drive, inter, goal = predict_dataset(model, data)
    errors = task_errors(probs, drive, inter, goal, data.labels)
    return {"model": str(model_path), "model_hash": model.meta.get("model_hash"), "backend": model.backend,
            "data": str(data_dir), "data_seed": data.manifest.get("seed"), "frames": len(data),
            "world_seed": (data.manifest.get("generator") or {}).get("world_seed"),
            "counts": counts(data.labels), "errors": errors,
            "per_hallway": hallway_confusion(probs, data.labels)}


def format_report(result: dict) -> str:
    lines = [f"model {result['model']} ({result['model_hash']}, {result['backend']}) on "
             f"{result['data']} (seed {result['data_seed']}, {result['frames']} frames)",
             format_errors(result["errors"], result["counts"]), "", "per hallway (localisation):"]
    for row in result["per_hallway"]:
        conf = ", ".join(f"{k}×{v}" for k, v in list(row["confused_with"].items())[:3]) or "-"
        acc = 100 * (1 - row["errors"] / row["frames"])
        lines.append(f"  hallway {row['hallway']:>2}: {row['frames']:>4} frames, {acc:5.1f}% right, "
                     f"mistaken for {conf}")
    return "\n".join(lines)


def write_json(result: dict, path: str | Path) -> None:
    atomic.write_json(path, result)


def record_in_model(model_path: str | Path, result: dict) -> None:
    """Add ``result``'s errors to the checkpoint's metadata, atomically; weights untouched."""
    import torch

    ckpt = read_checkpoint(model_path)
    ckpt["meta"].setdefault("metrics", {})["test"] = {
        "errors": result["errors"], "counts": result["counts"], "frames": result["frames"],
        "data_seed": result["data_seed"], "world_seed": result.get("world_seed")}
    with atomic.target(model_path) as tmp:
        torch.save(ckpt, tmp)
