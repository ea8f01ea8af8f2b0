"""Torch-vs-ONNX parity: the exported graph must give the checkpoint's outputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

TOLERANCE = {"hallway_probs": 1e-4, "driveable": 1e-4, "intersection": 1e-4, "goal": 1e-4}


def parity(model_path: str | Path, onnx_path: str | Path, frames: list[np.ndarray] | None = None) -> dict:
    """Max abs difference per output between torch eager and ONNX Runtime on ``frames``.

    Raises ModelError when any output differs by more than TOLERANCE (fp32 export;
    an INT8 file is compared but not held to it).
    """
    from hallnav.edge.inference import PerceptionModel
    from hallnav.shared.modelfile import ModelError
    from hallnav.training.checkpoint import load_model

    torch_model = load_model(model_path, backend="torch")
    ort_model = PerceptionModel.load(onnx_path)
    if frames is None:
        rng = np.random.default_rng(0)
        frames = [rng.integers(0, 256, (360, 640, 3), dtype=np.uint8) for _ in range(2)]
    worst = dict.fromkeys(TOLERANCE, 0.0)
    for f in frames:
        a, b = torch_model.infer(f), ort_model.infer(f)
        for name, x, y in (("hallway_probs", a.hallway_probs, b.hallway_probs), ("driveable", a.driveable, b.driveable),
                           ("intersection", a.intersection, b.intersection), ("goal", a.goal, b.goal)):
            worst[name] = max(worst[name], float(np.max(np.abs(np.asarray(x) - np.asarray(y)))))
    if ort_model.meta.get("precision") != "int8":
        bad = {k: v for k, v in worst.items() if v > TOLERANCE[k]}
        if bad:
            raise ModelError(f"{onnx_path}: ONNX outputs differ from torch by {bad} (tolerance 1e-4)")
    return worst
