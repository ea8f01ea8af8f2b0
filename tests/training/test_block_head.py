"""The block head on backbone A: trained and held out as the scene CNN is, on a real generated dataset."""

from __future__ import annotations

import numpy as np

from hallnav.shared.mapfile import load_map
from hallnav.shared.paths import shipped
from hallnav.training.block_head import train_block_head
from hallnav.training.scene_cnn import SceneData


def test_the_head_learns_blocks_that_its_features_tell_apart():
    map_ = load_map(shipped("deploy/maps/default.yaml"))
    rng = np.random.default_rng(0)
    n, blocks = 600, 12
    block = np.arange(n) % blocks
    centres = rng.normal(size=(blocks, 1280)).astype(np.float32)
    feats = centres[block] + 0.5 * rng.normal(size=(n, 1280)).astype(np.float32)
    hid, s = zip(*(map_.block_centre(int(b)) for b in block))
    xy = np.array([map_.directed[h].point_at(a) for h, a in zip(hid, s)])
    data = SceneData(np.zeros((n, 1, 1, 3), np.uint8), block, np.array(hid), np.array(s), xy, np.arange(n))
    _, r = train_block_head(feats, data, map_, epochs=15, hidden=64)
    assert r["frames"] == n // 5 and r["accuracy"] > 0.95 and r["median_m"] < 0.1
    _, chance = train_block_head(rng.normal(size=(n, 1280)).astype(np.float32), data, map_, epochs=15, hidden=64)
    assert chance["accuracy"] < 0.3      # features that say nothing: near chance (1 in 12)
    assert r["head_ms"] > 0 and r["head_params"] == 1280 * 64 + 64 + 64 * len(map_.blocks) + len(map_.blocks)
