"""The model file format: what a trained network carries, and how a runtime checks it.

Two files hold one network:

- the **training checkpoint** (``.pt``, written by ``hallnav train``): a torch
  zip with ``{"format": FORMAT, "version": 1, "arch", "state_dict", "meta"}``;
  a training artefact, read with torch (``hallnav.training.checkpoint``);
- the **exported model** (``.onnx``, written by ``hallnav export``): what the
  robot runs. Its graph takes uint8 (N, 360, 640, 3) RGB and returns the four
  outputs already activated; the same ``meta`` travels inside it as JSON under
  the ONNX metadata key ``META_KEY``.

``meta`` holds at least ``model_hash`` (12 hex digits of the weights),
``input_size`` ([width, height]), ``arch``, ``map`` and ``map_hash`` (the map
the network was trained for: its directed-ID table), and ``precision``.
This module is pure: it needs neither torch nor onnxruntime.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH

FORMAT = "hallnav-model"
VERSION = 1
META_KEY = "hallnav"
OUTPUTS = ("hallway_probs", "driveable", "intersection", "goal")
# A model with paper B's guide heads (hallnav train-guide) has three more: walkable probability (N, 90, 160),
# per OBJECT_CLASSES a centre heatmap (N, K, 45, 80), and box size and centre offset (N, 4, 45, 80).
GUIDE_OUTPUTS = ("walkable", "objects_heat", "objects_box")


class ModelError(ValueError):
    """A model file or an input frame a runtime cannot use; the message is one line."""


def check_meta(path: str | Path, meta: Any, expect_map_hash: str | None = None) -> dict:
    """Refuse metadata a runtime cannot use: wrong input size, or another map than the one in use."""
    if not isinstance(meta, dict) or not isinstance(meta.get("model_hash"), str):
        raise ModelError(f"{path}: model metadata without a 'model_hash'; export it with 'hallnav export'")
    size = meta.get("input_size")
    if list(size or []) != [INPUT_WIDTH, INPUT_HEIGHT]:
        raise ModelError(f"{path}: model input size {size}, this runtime expects [{INPUT_WIDTH}, {INPUT_HEIGHT}]")
    if expect_map_hash is not None and meta.get("map_hash") != expect_map_hash:
        raise ModelError(f"{path}: model was trained for map {meta.get('map')!r} "
                         f"(hash {meta.get('map_hash')}), but the map in use has hash "
                         f"{expect_map_hash}; use a model trained for this map")
    return meta
