"""Test a model on a dataset: paper A's four Table 1 errors, a per-hallway summary and the guide's steps.

Usage:
    hallnav eval --model models/default.pt --data data/test
    hallnav eval --model models/default.pt --data data/test --json out/eval.json
    hallnav eval --model models/default.pt --data data/test --record     # store the figures in the model

The model runs through the edge runtime (hallnav.edge.inference), so what is
measured is what the robot runs. A model for another map than the dataset's
is refused. ``--record`` writes the errors into the .pt file's metadata
(``metrics.test``; the weights and their hash are unchanged), so the shipped
model says how it was tested and CI can check it has not regressed.

On a dataset with dense labels (``--dense-labels``: walkable mask and depth,
hallnav/shared/dataset_dense.py) it also scores the guide's three step
distances (hallnav/edge/guide/steps.py, the default ``edge.guide`` settings):
the model's driveable boundary through the edge's virtual scan against the
ground truth of the frame's walkable mask and depth (hallnav/edge/guide/truth.py),
as the share of frames within one step and the mean error in steps, next to
the guide's target (within one step on >= 95 % of frames; paper B gives no figure). The
frame's own driveable label through the same scan is scored beside it: what a
perfect 64-column boundary would give. Without dense labels the report is
paper A's alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hallnav.edge.guide.detect import walkable_points
from hallnav.edge.guide.truth import SIDES, boundary_steps, floor_steps, label_steps
from hallnav.edge.inference import PerceptionModel
from hallnav.edge.perception import Projector
from hallnav.shared import atomic
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.progress import Progress
from hallnav.training.checkpoint import load_model, read_checkpoint
from hallnav.training.data import Dataset, open_dataset
from hallnav.training.metrics import counts, format_errors, hallway_confusion, task_errors

STEPS_TARGET = 0.95  # the guide's target: step distances within one step of the depth ground truth on >= 95 % of frames


def predict_dataset(model: PerceptionModel, data: Dataset, batch: int = 8, label: str = "evaluating",
                    guide: list | None = None) -> tuple[np.ndarray, ...]:
    """All four outputs for every frame of ``data``, in dataset order; a model's guide outputs
    (walkable, heat, box) go to ``guide`` when it is a list."""
    outs: list[list[np.ndarray]] = [[], [], [], []]
    extra: list[list[np.ndarray]] = [[], [], []]
    with Progress(len(data), label) as bar:
        for s in range(0, len(data), batch):
            idx = range(s, min(s + batch, len(data)))
            frames = np.stack([data.load_image(i) for i in idx])
            result = model.infer_batch(frames)
            for acc, o in zip(outs, result):
                acc.append(np.asarray(o).reshape(len(idx), -1))
            if guide is not None and len(result) == 7:
                for acc, o in zip(extra, result[4:]):
                    acc.append(np.asarray(o, np.float32))
            bar.update(len(idx))
    if guide is not None and extra[0]:
        guide.extend(np.concatenate(o) for o in extra)
    probs, drive, inter, goal = (np.concatenate(o) for o in outs)
    return probs, drive, inter.reshape(-1), goal


def evaluate(model_path: str | Path, data_dir: str | Path, backend: str = "auto") -> dict:
    data = open_dataset(data_dir)
    model = load_model(model_path, backend=backend, expect_map_hash=data.map_hash)
    guide: list[np.ndarray] = []
    probs, drive, inter, goal = predict_dataset(model, data, guide=guide)
    errors = task_errors(probs, drive, inter, goal, data.labels)
    return {"model": str(model_path), "model_hash": model.meta.get("model_hash"), "backend": model.backend,
            "data": str(data_dir), "data_seed": data.manifest.get("seed"), "frames": len(data),
            "world_seed": (data.manifest.get("generator") or {}).get("world_seed"),
            "counts": counts(data.labels), "errors": errors,
            "per_hallway": hallway_confusion(probs, data.labels),
            "steps": step_errors(data_dir, drive, guide[0] if guide else None),
            "guide": guide_figures(data_dir, guide) if guide else None}


def guide_figures(data_dir: str | Path, guide: list[np.ndarray]) -> dict | None:
    """Walkable IoU, pixel accuracy and AP@0.5 of a model's guide heads on the frames with dense labels."""
    from hallnav.training.guide_train import figures

    ds = read_dataset(data_dir)
    rows = np.array([i for i in range(len(ds)) if (ds.dense(i) or {}).get("classes")], int)
    if not len(rows):
        return None
    walk, heat, box = (g[rows] for g in guide)
    return figures(walk, heat, box, ds, rows)


def _side_errors(pred: np.ndarray, true: np.ndarray) -> dict:
    """Per side: share of frames within one step, mean |error| and mean error (pred - truth), in steps; and
    ``all``: frames with all three within one step, the errors over all three."""
    err = pred - true
    out = {side: {"within_one": float(np.mean(np.abs(err[:, k]) <= 1)),
                  "mean_abs_steps": float(np.mean(np.abs(err[:, k]))), "bias_steps": float(np.mean(err[:, k]))}
           for k, side in enumerate(SIDES)}
    out["all"] = {"within_one": float(np.mean((np.abs(err) <= 1).all(axis=1))),
                  "mean_abs_steps": float(np.mean(np.abs(err))), "bias_steps": float(np.mean(err))}
    return out


def step_errors(data_dir: str | Path, drive: np.ndarray, walkable: np.ndarray | None = None) -> dict | None:
    """The step-distance errors of the predicted boundaries ``drive`` (dataset order) -- or, for a model with
    the guide heads, of its ``walkable`` segmentation, as the edge's guide uses it -- on the frames with a
    class map and depth; None when the dataset has none."""
    ds = read_dataset(data_dir)
    idx = [i for i in range(len(ds)) if (ds.dense(i) or {}).get("classes") and (ds.dense(i) or {}).get("depth")]
    if not idx:
        return None
    camera = ds.camera
    projector = Projector(camera)
    true, pred, label = [], [], []
    named: dict[str, int] = {}
    with Progress(len(idx), "step distances") as bar:
        for i in idx:
            t = label_steps(ds.load_walkable(i, frame_size=True), ds.load_depth(i, frame_size=True), camera,
                            ds.objects(i))
            true.append([t.side(s) for s in SIDES])
            guess = boundary_steps(drive[i], camera, projector=projector) if walkable is None else \
                floor_steps(walkable_points(walkable[i], projector), camera)
            pred.append([guess.side(s) for s in SIDES])
            if ds.records[i].get("driveable") is not None:
                label.append([boundary_steps(ds.records[i]["driveable"], camera, projector=projector).side(s)
                              for s in SIDES] + true[-1])
            if t.obstacle is not None:
                named[t.obstacle] = named.get(t.obstacle, 0) + 1
            bar.update(1)
    true_a, label_a = np.array(true), np.array(label).reshape(-1, 6)
    return {"frames": len(idx), "step_m": t.step_m, "target_within_one": STEPS_TARGET,
            "source": "driveable boundary" if walkable is None else "walkable segmentation",
            "model": _side_errors(np.array(pred), true_a),
            "label": _side_errors(label_a[:, :3], label_a[:, 3:]) if len(label_a) else None,
            "label_frames": len(label_a), "truth_mean_steps": dict(zip(SIDES, true_a.mean(axis=0).tolist())),
            "truth_obstacle_frames": named}


def format_steps(steps: dict) -> str:
    """The step-distance block of the report (``step_errors``)."""
    target = 100 * steps["target_within_one"]
    lines = [f"step distances ({steps['step_m']:g} m steps, paper B) on {steps['frames']} frames with dense labels, "
             f"the model's {steps.get('source', 'driveable boundary')} against the walkable mask and depth:",
             f"{'':<22}{'ahead':>8}{'left':>8}{'right':>8}{'all 3':>8}   target"]

    def block(name: str, err: dict, mark: bool) -> None:
        cols = (*SIDES, "all")
        within = [100 * err[s]["within_one"] for s in cols]
        tail = (f"   >= {target:.0f}%  " + ("ok" if min(within) >= target else "BELOW")) if mark else ""
        lines.append(f"{name + ' within 1 step':<22}" + "".join(f"{w:>7.1f}%" for w in within) + tail)
        lines.append(f"{'  mean |error|, steps':<22}" + "".join(f"{err[s]['mean_abs_steps']:>8.2f}" for s in cols))
        lines.append(f"{'  bias, steps':<22}" + "".join(f"{err[s]['bias_steps']:>+8.2f}" for s in cols))

    block("model", steps["model"], True)
    if steps.get("label"):
        block("label", steps["label"], False)
        lines.append("  (label: the frames' own driveable boundary through the same scan, what a perfect "
                     "64-column boundary gives)")
    mean = steps["truth_mean_steps"]
    lines.append(f"{'truth, mean steps':<22}" + "".join(f"{mean[s]:>8.1f}" for s in SIDES)
                 + "   (paper B reports no figure for its distances)")
    named = steps["truth_obstacle_frames"]
    seen = ", ".join(f"{k} {v}" for k, v in sorted(named.items(), key=lambda kv: -kv[1])) or "none"
    lines.append(f"nearest named obstacle in the truth on {sum(named.values())} frames ({seen}); "
                 "the detector, where the model has one: its AP below")
    return "\n".join(lines)


def format_report(result: dict) -> str:
    lines = [f"model {result['model']} ({result['model_hash']}, {result['backend']}) on "
             f"{result['data']} (seed {result['data_seed']}, {result['frames']} frames)",
             format_errors(result["errors"], result["counts"]), "", "per hallway (localisation):"]
    for row in result["per_hallway"]:
        conf = ", ".join(f"{k}×{v}" for k, v in list(row["confused_with"].items())[:3]) or "-"
        acc = 100 * (1 - row["errors"] / row["frames"])
        lines.append(f"  hallway {row['hallway']:>2}: {row['frames']:>4} frames, {acc:5.1f}% right, "
                     f"mistaken for {conf}")
    if result.get("steps"):
        lines += ["", format_steps(result["steps"])]
    if result.get("guide"):
        from hallnav.training.guide_train import format_figures

        lines += ["", f"guide heads on {result['guide']['frames']} frames with dense labels:",
                  *format_figures(result["guide"])]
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
