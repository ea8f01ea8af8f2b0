"""Paper B's scene CNN: its layout, training on sim frames' block labels, the ONNX the edge runs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hallnav.edge.inference import ModelError
from hallnav.edge.scene import ScenePositioner
from hallnav.shared.config import ConfigError
from hallnav.shared.mapfile import load_map
from hallnav.sim.collect import generate
from hallnav.training import scene_cnn


def test_the_network_is_paper_bs():
    net = scene_cnn.SceneCNN(35)
    convs = [m for m in net.features if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 32, 64, 64, 128, 128]
    assert all(c.kernel_size == (3, 3) and c.stride == (1, 1) for c in convs)
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in net.features) == 3
    fcs = [m for m in net.classifier if isinstance(m, torch.nn.Linear)]
    assert [f.out_features for f in fcs] == [1024, 512, 35]
    assert net(torch.zeros(2, 64, 64, 3, dtype=torch.uint8)).shape == (2, 35)


@pytest.fixture
def scene_data(tmp_path, small_map_path):
    out, _ = generate(small_map_path, tmp_path / "d", 40, seed=3, pedestrians_share=0.0, approach_share=0.0,
                      progress=False)
    m = load_map(small_map_path)
    return m, scene_cnn.load_scene_data(out, m, progress=False)


def test_training_fits_the_blocks_and_reports_figures(scene_data, tmp_path):
    m, data = scene_data
    assert len(data) == 40 and data.images.shape == (40, 64, 64, 3) and data.held_out().sum() == 8
    net, result = scene_cnn.train_scene(data, m, epochs=4, batch=16, seed=0, threads=1, progress=False)
    assert result["loss"][-1] < result["loss"][0]
    assert result["frames"] == 8 and result["train_frames"] == 32 and result["blocks"] == len(m.blocks)
    assert 0.0 <= result["accuracy"] <= 1.0 and len(result["error_m"]) == 2 and result["median_m"] >= 0.0
    # Perfect predictions give no error; the figures are computed, not assumed.
    test = data.subset(data.held_out())
    exact = scene_cnn.figures(test.block, test, m)   # a block spans the width: lateral offsets stay
    assert exact["accuracy"] == 1.0 and exact["hallway_accuracy"] == 1.0 and exact["median_m"] < 1.6

    path = scene_cnn.save(net, m, {"test": result}, tmp_path / "scene.pt")
    again, meta = scene_cnn.load(path)
    assert meta["blocks"] == len(m.blocks) and meta["map_hash"] == m.hash
    # The edge's ONNX agrees with torch, and its fix is the block's centre.
    edge = ScenePositioner.load(path.with_suffix(".onnx"), m)
    rgb = np.random.default_rng(0).integers(0, 255, (360, 640, 3), dtype=np.uint8)
    small = scene_cnn.shrink(rgb)
    expected = int(again(torch.from_numpy(small[None])).argmax())
    fix = edge.locate(rgb)
    assert fix.block == expected and (fix.hallway, fix.along_m) == m.block_centre(expected)
    assert 0.0 < fix.confidence <= 1.0 and 0.0 < fix.sigma_m < m.block_m
    # The edge config names it; the parts then carry a fix source that the loop asks once a frame.
    from hallnav.edge import config as C
    from hallnav.edge.build import make_fixes

    cfg = C.load_edge_config(None, {"positioning": {"scene_model": str(path.with_suffix(".onnx"))}})
    fixes = make_fixes(cfg, m)
    scene, wifi = fixes.fixes(rgb, 0.0)
    assert scene == (fix.hallway, fix.along_m, fix.sigma_m, fix.confidence) and wifi is None
    assert fixes.fixes(rgb, 0.1) == (None, None)          # twice a second, not every frame
    with pytest.raises(ConfigError, match="wifi_model: needs wifi, the robot.s iw source"):
        C.load_edge_config(None, {"positioning": {"wifi_model": "models/wifi.npz"}})


def test_a_model_of_another_map_is_refused(scene_data, tmp_path, default_map_path):
    m, data = scene_data
    net = scene_cnn.SceneCNN(len(m.blocks))
    path = scene_cnn.save(net, m, {}, tmp_path / "scene.pt")
    with pytest.raises(ModelError, match="scene model for map"):
        ScenePositioner.load(path.with_suffix(".onnx"), load_map(default_map_path))
    (tmp_path / "junk.onnx").write_bytes(b"not onnx")
    with pytest.raises(ModelError, match="not a loadable ONNX model"):
        ScenePositioner.load(tmp_path / "junk.onnx", m)
