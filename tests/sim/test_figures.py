"""Paper A's Fig. 3 / Fig. 5 drawings (hallnav/sim/figures.py) and `hallnav dataset show`."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hallnav.cli import main
from hallnav.shared.camera import CameraModel
from hallnav.shared.dataset_writer import DatasetWriter
from hallnav.sim.figures import (
    MAGENTA,
    YELLOW,
    boundary_pixels,
    draw_birdseye,
    draw_overlay,
    ground_boundary,
    prediction_fields,
)


def _near(img: np.ndarray, colour, tol: int = 40) -> np.ndarray:
    return np.all(np.abs(img.astype(int) - np.array(colour)) <= tol, axis=-1)


def test_overlay_draws_boundary_goal_and_text_without_touching_input():
    rgb = np.full((360, 640, 3), 60, np.uint8)
    before = rgb.copy()
    d = np.full(64, 0.25)
    out = draw_overlay(rgb, d, (0.75, 0.5), hallway=12, intersection=1, conf=0.97)
    assert np.array_equal(rgb, before) and out.shape == rgb.shape
    yellow = _near(out, YELLOW)
    rows = np.flatnonzero(yellow.any(axis=1))
    assert abs(np.median(rows) - (360 - 90 - 0.5)) <= 2          # the line sits at 25 % from the bottom
    assert yellow[:, 5:635].any(axis=0).mean() > 0.95              # ... across the whole width
    assert _near(out[175:186, 475:486], MAGENTA).mean() > 0.8      # goal dot at (480, 180)
    assert _near(out[:40, 400:], MAGENTA).sum() > 50              # hallway text top right
    blank = draw_overlay(rgb, None, None, None, None)
    assert not _near(blank, YELLOW).any()


def test_boundary_pixels_are_slice_centres():
    u, v = boundary_pixels([0.0, 1.0] * 32)
    assert u[0] == pytest.approx(4.5) and u[63] == pytest.approx(634.5)
    assert v[0] == pytest.approx(359.5) and v[1] == pytest.approx(-0.5)


def test_birdseye_projects_the_boundary_on_the_floor():
    cam = CameraModel()
    near = ground_boundary(np.full(64, 0.1), cam)
    far = ground_boundary(np.full(64, 0.3), cam)
    assert near.shape == (64, 2) and np.all(np.isfinite(far))
    assert np.all(far[:, 0] > near[:, 0])                       # higher in the image = farther ahead
    assert np.all(np.diff(near[:, 1]) < 0)                      # left of the image = left (+y) of the robot
    # Back-projection: the ground points land on the boundary pixels again.
    u, v = boundary_pixels(np.full(64, 0.3))
    pu, pv = cam.ground_to_pixel(far[:, 0], far[:, 1])
    assert np.allclose(pu, u, atol=0.5) and np.allclose(pv, v, atol=0.5)
    sky = ground_boundary(np.full(64, 1.0), cam, max_range_m=10.0)
    assert np.allclose(np.hypot(sky[:, 0], sky[:, 1]), 10.0)   # above the horizon: clamped

    def free_area(img):  # the translucent green free-space polygon
        g = img.astype(int)
        return int(((g[..., 1] - g[..., 0] > 40) & (g[..., 1] - g[..., 2] > 30)).sum())

    small = free_area(draw_birdseye(np.full(64, 0.2), cam))
    large = free_area(draw_birdseye(np.full(64, 0.35), cam))
    assert 0 < small < large


def test_show_command(tmp_path, capsys):
    root = tmp_path / "ds"
    with DatasetWriter(root, camera=CameraModel(), seed=0) as w:
        w.add(np.full((360, 640, 3), 80, np.uint8), {"hallway": 3, "driveable": [0.3] * 64, "goal": [0.5, 0.45],
                                                      "intersection": 0})
    out = tmp_path / "f.png"
    assert main(["dataset", "show", str(root), "--index", "0", "-o", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (360, 640, 3)
    assert main(["dataset", "show", str(root), "--birdseye", "-o", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (360, 1000, 3)
    capsys.readouterr()
    assert main(["dataset", "show", str(root), "--index", "5", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--index 5 out of range" in err
    assert main(["dataset", "show", str(root), "-o", str(tmp_path / "f.gif")]) == 2
    assert "expected a .png or .jpg" in capsys.readouterr().err
    assert main(["dataset", "show", str(root), "--prediction", "-o", str(out)]) == 1
    assert "frame 0 has no recorded prediction" in capsys.readouterr().err


def test_show_a_recorded_prediction(tmp_path):
    root = tmp_path / "rec"
    with DatasetWriter(root, camera=CameraModel(), source="recorded") as w:
        w.add(np.full((360, 640, 3), 80, np.uint8), None, meta={"source": "edge"},
              prediction={"hallway": 4, "hallway_conf": 0.91, "hallway_filtered": 4, "driveable": [64] * 64,
                          "intersection": 0.2, "goal": [0.5, 0.4]},
              command={"v": 0.4, "w": 0.0})
    out = tmp_path / "p.png"
    assert main(["dataset", "show", str(root), "--prediction", "-o", str(out)]) == 0
    img = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    rows = np.flatnonzero(_near(img, YELLOW).any(axis=1))
    assert abs(np.median(rows) - (360 - 360 * 64 / 255 - 0.5)) <= 2   # bytes x 255 read as fractions
    assert prediction_fields({"hallway": 4, "conf": 0.5, "driveable": [0.2] * 64})[4] == 0.5  # edge/record.py
