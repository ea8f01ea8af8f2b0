"""Paper B's scene positioning on the robot: the block a frame was taken in, as a fix along a hallway.

Usage::

    from hallnav.edge.scene import ScenePositioner
    scene = ScenePositioner.load("models/scene.onnx", map_)
    fix = scene.locate(rgb)        # rgb: (360, 640, 3) uint8
    fix.hallway, fix.along_m, fix.confidence

The network (``hallnav train-scene``, hallnav.training.scene_cnn) classifies
the frame shrunk to 64x64 into one of the map's blocks (``Map.blocks``); the
block's centre is the fix, and its standard deviation is that of a position
uniform over the block (length / sqrt(12)). The model file carries the map
hash and block count it was trained on; a model of another map or another
cut of blocks is refused with a line naming both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hallnav.edge.inference import ModelError, open_session
from hallnav.shared.mapfile import Map

META_KEY = "hallnav_scene"
SIZE = 64


@dataclass(frozen=True)
class SceneFix:
    block: int
    confidence: float  # softmax probability of the block
    hallway: int  # directed hallway of the block
    along_m: float  # its centre, metres from the hallway's start
    sigma_m: float  # standard deviation of the position within the block
    xy: tuple[float, float]


class ScenePositioner:
    """A loaded scene network; ``locate`` is one frame's fix."""

    def __init__(self, session, meta: dict, map_: Map):
        self.session = session
        self.meta = meta
        self.map = map_
        self._input = session.get_inputs()[0].name

    @classmethod
    def load(cls, path: str | Path, map_: Map, threads: int | None = 1) -> ScenePositioner:
        session, meta = open_session(Path(path), threads, META_KEY, "hallnav train-scene")
        if meta.get("map_hash") != map_.hash or meta.get("blocks") != len(map_.blocks):
            raise ModelError(f"{path}: scene model for map {meta.get('map')!r} ({meta.get('map_hash')}, "
                             f"{meta.get('blocks')} blocks), not {map_.name!r} "
                             f"({map_.hash}, {len(map_.blocks)} blocks)")
        return cls(session, meta, map_)

    def locate(self, rgb: np.ndarray) -> SceneFix:
        import cv2

        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ModelError(f"scene positioning takes an (H, W, 3) uint8 RGB frame, got {rgb.shape} {rgb.dtype}")
        small = cv2.resize(rgb, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
        logits = self.session.run(None, {self._input: small[None]})[0][0].astype(np.float64)
        p = np.exp(logits - logits.max())
        p /= p.sum()
        block = int(p.argmax())
        hid, along = self.map.block_centre(block)
        bounds = self.map.block_bounds(hid)
        k = self.map.blocks[block][1]
        x, y = self.map.directed[hid].point_at(along)
        return SceneFix(block, float(p[block]), hid, along, float(bounds[k + 1] - bounds[k]) / math.sqrt(12.0),
                        (float(x), float(y)))
