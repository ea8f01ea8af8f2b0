"""The guide's step distances from rendered frames' dense labels, and `dataset show` drawing them.

The ground truth (walkable mask and depth, hallnav/edge/guide/truth.py) and the frame's own driveable
label through the edge's scan measure the same floor two ways; on frames without obstacles they must
agree within a step wherever a step is a few pixels (nearer than 4 m; beyond, one pixel row of the
64-column label is about a step), and on most sides overall.
"""

from __future__ import annotations

import pytest

from hallnav.cli import main
from hallnav.edge.guide.truth import SIDES, boundary_steps, label_steps
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.mapfile import default_map_path
from hallnav.sim.collect import generate


@pytest.fixture(scope="module")
def free_frames(tmp_path_factory):
    out, _ = generate(default_map_path(), tmp_path_factory.mktemp("steps") / "free", 10, seed=11,
                      pedestrians_share=0.0, progress=False, dense=True)
    return read_dataset(out)


def test_truth_agrees_with_the_driveable_label_on_obstacle_free_frames(free_frames):
    ds, cam = free_frames, free_frames.camera
    near, total, within = 0, 0, 0
    for i in range(len(ds)):
        assert ds.objects(i) == []
        truth = label_steps(ds.load_walkable(i, frame_size=True), ds.load_depth(i, frame_size=True), cam)
        label = boundary_steps(ds.records[i]["driveable"], cam)
        for side in SIDES:
            err = abs(truth.side(side) - label.side(side))
            total += 1
            within += err <= 1
            if truth.side(side) < 10:
                near += 1
                assert err <= 1, f"frame {i} {side}: truth {truth.side(side)} steps, label {label.side(side)}"
    assert near >= 10  # the check above ran on real hallway sides, not only on far-off ones
    assert within / total >= 0.8
    assert len({label_steps(ds.load_walkable(i, True), ds.load_depth(i, True), cam).ahead for i in range(len(ds))}) > 3


def test_show_draws_the_three_step_distances(free_frames, tmp_path):
    import cv2

    ds = free_frames
    k = 0
    png = tmp_path / "steps.png"
    assert main(["dataset", "show", str(ds.root), "--index", str(k), "-o", str(png)]) == 0
    img = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB).astype(int)
    raw = ds.load_image(k).astype(int)
    white = (img.min(axis=2) > 225) & (raw.min(axis=2) < 200)
    # The ray ahead runs up the middle of the image from its bottom edge; the side rays leave it left and right.
    assert white[300:, 315:326].sum() > 60
    assert white[300:, :300].sum() > 60 and white[300:, 340:].sum() > 60
    # ... with "N steps" for the frame's truth: the count is drawn, so the picture depends on it.
    truth = label_steps(ds.load_walkable(k, True), ds.load_depth(k, True), ds.camera)
    assert 0 < truth.ahead < 20


def test_show_model_needs_dense_labels(tmp_path, small_map_path):
    out, _ = generate(small_map_path, tmp_path / "plain", 1, seed=1, progress=False)
    code = main(["dataset", "show", str(out), "--model", "x.onnx", "-o", str(tmp_path / "a.png")])
    assert code == 2
