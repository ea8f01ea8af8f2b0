"""Paper B's guide heads: targets, the decoder that the edge runs, the figures, and the network's outputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hallnav.edge.guide.detect import decode, walkable_points
from hallnav.edge.inference import RawPrediction
from hallnav.edge.perception import PerceptionPipeline, Projector
from hallnav.shared.camera import CameraModel
from hallnav.training import guide_train as G
from hallnav.training.guide_heads import GRID, detection_target, focal_loss
from hallnav.training.model import HallNet, RuntimeWrapper

OBJECTS = [{"class": "person", "box": [300.0, 120.0, 340.0, 260.0]},
           {"class": "chair", "box": [100.0, 200.0, 150.0, 250.0]}]


def test_a_box_survives_its_target_and_the_decoder():
    heat, box, mask = detection_target(OBJECTS)
    assert heat.shape == (5, *GRID) and mask.sum() == 2
    found = {d.name: d for d in decode(heat, box, threshold=0.9)}
    assert set(found) == {"person", "chair"}
    for ob in OBJECTS:
        assert np.allclose(found[ob["class"]].box, ob["box"], atol=1e-3)
    assert found["person"].foot == (320.0, 260.0)


def test_the_decoder_keeps_one_peak_per_object_and_drops_weak_ones():
    heat, box, _ = detection_target(OBJECTS)
    assert len(decode(heat, box, threshold=0.3)) == 2      # the Gaussians' shoulders are not peaks
    assert decode(heat * 0.2, box, threshold=0.3) == []


def test_average_precision_orders_by_score():
    truth = {0: [(0, 0, 10, 10)], 1: [(0, 0, 10, 10)]}
    assert G.average_precision([(0, 0.9, (0, 0, 10, 10)), (1, 0.8, (0, 0, 10, 10))], truth) == pytest.approx(1.0)
    # a false positive ranked first halves the precision at both recalls
    ap = G.average_precision([(0, 0.95, (50, 50, 60, 60)), (0, 0.9, (0, 0, 10, 10)), (1, 0.8, (1, 1, 10, 10))],
                             truth)
    assert ap == pytest.approx(2 / 3)
    assert G.average_precision([(0, 0.9, (0, 0, 10, 10))], truth) == pytest.approx(0.5)   # half recalled
    assert G.average_precision([], {0: []}) is None


def test_recall_by_size_counts_each_true_box_in_its_size_bin_once():
    truth = {0: [(0, 0, 20, 20), (50, 50, 60, 60)], 1: [(0, 0, 100, 100)], 2: [(0, 0, 300, 300)]}
    found = [(0, 0.9, (0, 0, 20, 20)), (0, 0.8, (1, 1, 20, 20)), (1, 0.8, (0, 0, 100, 90)), (2, 0.5, (0, 0, 30, 30))]
    bins = G.recall_by_size(found, truth)
    assert [b["n"] for b in bins] == [2, 0, 1, 1]
    assert [b["recall"] for b in bins] == [0.5, None, 1.0, 0.0]   # a box far too small is no hit


def test_the_floor_ends_where_the_walkable_probability_crosses_a_half():
    projector = Projector(CameraModel())
    walk = np.zeros((90, 160))
    walk[45:, :80] = 1.0                      # left half: the bottom half walkable, a sharp edge
    walk[:, 80:120] = 1.0                     # walkable to the top: the range
    walk[50:, 120:] = 1.0
    walk[49, 120:] = 0.75                     # a soft edge: 0.75 then 0.25, the crossing half way
    walk[48, 120:] = 0.25
    pts = walkable_points(walk, projector)
    assert pts.shape == (160, 2)
    # the crossing between the centres of the last cell above and the first below a half: 45 and 41 cells up
    for c, v in ((10, 360 - 45 * 4.0), (130, 360 - 41 * 4.0)):
        assert np.allclose(pts[c], projector.ground((c + 0.5) * 4, v)), c
    assert np.allclose(np.hypot(pts[80:120, 0], pts[80:120, 1]), projector.max_range_m)


def test_focal_loss_is_small_when_the_heatmap_is_right():
    heat, _, _ = detection_target(OBJECTS)
    target = torch.from_numpy(heat)[None]
    good = torch.logit(target.clamp(1e-3, 1 - 1e-3))
    assert float(focal_loss(good, target)) < 0.01 * float(focal_loss(torch.zeros_like(good), target))


def test_the_heads_learn_a_fixed_batch():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    maps = {"f8": rng.normal(size=(4, 40, 45, 80)).astype(np.float16),
            "f16": rng.normal(size=(4, 112, 23, 40)).astype(np.float16),
            "f32": rng.normal(size=(4, 320, 12, 20)).astype(np.float16)}
    walk = np.zeros((4, 90, 160), np.float32)
    walk[:, 50:] = 1.0
    maps["f8"][:, 0] = np.where(np.arange(45)[:, None] >= 25, 3.0, -3.0)   # the floor shows in the features
    heat, box, mask = detection_target(OBJECTS)
    tgt = {"walk": walk, "aux": np.zeros((4, 23, 40), np.float32), "heat": np.stack([heat] * 4),
           "box": np.stack([box] * 4), "mask": np.stack([mask] * 4)}
    _, history = G.train_heads(maps, tgt, epochs=25, batch=4, lr=1e-2, width=16)
    assert history[-1]["walkable"] < 0.6 * history[0]["walkable"]   # a head that learns nothing stays at 0.69
    assert history[-1]["heat"] < history[0]["heat"]


def test_the_guide_heads_leave_the_four_outputs_bit_for_bit():
    torch.manual_seed(1)
    net = HallNet(pretrained=False).eval()
    rgb = torch.randint(0, 255, (1, 360, 640, 3), dtype=torch.uint8)
    with torch.no_grad():
        before = RuntimeWrapper(net)(rgb)
        net.attach_guide(16)
        net.guide.eval()
        after = RuntimeWrapper(net)(rgb)
    assert len(before) == 4 and len(after) == 7
    assert all(torch.equal(a, b) for a, b in zip(before, after))
    walk, heat, box = after[4:]
    assert walk.shape == (1, 90, 160) and heat.shape == (1, 5, 45, 80) and box.shape == (1, 4, 45, 80)


def test_perception_turns_the_guide_outputs_into_floor_and_named_obstacles():
    heat, box, _ = detection_target(OBJECTS)
    walk = np.zeros((90, 160), np.float32)
    walk[60:] = 1.0
    raw = RawPrediction(np.eye(64, dtype=np.float32)[1], np.full(64, 0.6, np.float32), 0.0,
                        np.array([0.5, 0.4], np.float32), walkable=walk, objects_heat=heat, objects_box=box)
    p = PerceptionPipeline(CameraModel(), guide=True).process(raw, 1, 0, 1.0, 0.0)
    assert PerceptionPipeline(CameraModel()).process(raw, 1, 0, 1.0, 0.0).walkable_xy is None   # guide mode off
    floor = np.hypot(p.walkable_xy[:, 0], p.walkable_xy[:, 1])
    assert floor.shape == (160,) and floor.max() < p.scan.range.min()   # a third of the height, nearer than 0.6
    names = {o.name: o for o in p.objects}
    assert set(names) == {"person", "chair"}
    assert names["person"].x > 0.5 and abs(names["person"].y) < 0.3          # ahead, near the middle
    assert names["chair"].y > 0.3                                            # left of the image: left


def test_the_heads_cost_is_counted_once():
    from hallnav.training.bench import count_flops

    net = HallNet(pretrained=False)
    base = count_flops(net)
    net.attach_guide(48)
    heads = count_flops(net) - base
    assert 0.1e9 < heads < 0.1 * base      # a head: a few per cent of the 7.26 GFLOP, not a second backbone
