"""Paper B's PSPNet as a separate small network: its shape, that it learns, and the figures it shares with the head."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hallnav.training import pspnet_small as P
from hallnav.training.guide_heads import WALKABLE_SIZE
from hallnav.training.guide_train import walkable_figures


def test_same_input_and_output_as_the_head_with_an_aux_output_and_21_pooled_blocks():
    net = P.SmallPSPNet(16).eval()
    with torch.inference_mode():
        walk, aux = net(torch.rand(2, 3, 360, 640))
    assert walk.shape == (2, 1, *WALKABLE_SIZE)   # 160 x 90, as the head's
    assert aux.shape[:2] == (2, 1)
    assert sum(b * b for b in net.ppm.bins) == 21


def test_it_learns_where_the_floor_is():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 60, size=(4, 360, 640, 3), dtype=np.uint8)
    frames[:, 200:] += 150    # a bright floor below row 200
    walk = np.zeros((4, *WALKABLE_SIZE), np.float32)
    walk[:, 50:] = 1.0
    net, history = P.train(frames, walk, epochs=30, batch=4, width=8)
    assert history[-1] < 0.6 * history[0]          # learning nothing stays near 1.0 (0.69 + 0.4 * 0.69)
    prob = P.predict(net, frames[:1])[0]
    assert prob[70:].mean() > prob[:30].mean() + 0.3   # floor below, not above


def test_walkable_figures_count_pixels_at_the_frames_size():
    mask = np.zeros((360, 640), bool)
    mask[180:] = True
    data = SimpleNamespace(load_walkable=lambda i, frame_size: mask)
    right = np.zeros((1, *WALKABLE_SIZE), np.float32)
    right[:, 45:] = 1.0
    assert walkable_figures(right, data, [0]) == {"walkable_iou": 1.0, "pixel_accuracy": 1.0}
    half = walkable_figures(np.ones((1, *WALKABLE_SIZE), np.float32), data, [0])
    assert half["walkable_iou"] == pytest.approx(0.5) and half["pixel_accuracy"] == pytest.approx(0.5)


def test_the_command_needs_a_model_with_guide_heads(tmp_path):
    from hallnav.training.model import HallNet
    from hallnav.training.train import save_model

    save_model(HallNet(pretrained=False), {"arch": "hallnet-lite0"}, tmp_path / "m.pt")
    with pytest.raises(ValueError, match="no guide heads"):
        P.compare_command(str(tmp_path / "m.pt"), str(tmp_path), str(tmp_path))


def test_frames_of_another_building_are_refused():
    from hallnav.training.guide_train import same_map

    ours = SimpleNamespace(root="ours", manifest={"map_hash": "abc"})
    theirs = SimpleNamespace(root="theirs", manifest={"map_hash": "def"})
    same_map({"meta": {"map_hash": "abc"}}, ours, ours)
    with pytest.raises(ValueError, match="theirs: made on map def, the model's is abc"):
        same_map({"meta": {"map_hash": "abc"}}, ours, theirs)


@pytest.mark.parametrize("command, option", [("train-pspnet", "--epochs"), ("train-pspnet", "--limit"),
                                             ("train-guide", "--width"), ("train-scene", "--batch"),
                                             ("train-block-head", "--threads")])
def test_a_count_below_one_is_refused_by_name(capsys, command, option):
    from hallnav.cli import main

    args = {"train-pspnet": ["--data", "d", "--test", "t"], "train-guide": ["--data", "d", "--test", "t", "--out", "o"],
            "train-scene": ["--data", "d", "--out", "o"], "train-block-head": ["--data", "d"]}[command]
    assert main([command, *args, option, "0"]) == 2
    assert f"{option} must be at least 1, got 0" in capsys.readouterr().err
