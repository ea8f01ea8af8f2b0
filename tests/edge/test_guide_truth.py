"""The step distances' ground truth from dense labels (hallnav/edge/guide/truth.py), on synthetic frames.

A frame is made from the camera model alone: the floor is walkable out to a round wall at a known
horizontal distance from the camera, the depth is the floor's distance below it and the wall's above,
so the walkable boundary and its steps are known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.edge.guide.truth import boundary_steps, label_steps, walkable_boundary
from hallnav.shared.camera import CameraModel

CAM = CameraModel()


def round_room(radius_m: float, sky_cols: slice | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(walkable, depth) of a floor ending in a wall ``radius_m`` (horizontal) from the camera all round."""
    v, u = np.mgrid[0:CAM.height, 0:CAM.width].astype(float)
    x, y = CAM.pixel_to_ground(u, v)
    floor = np.hypot(x - CAM.forward_offset_m, y)
    walkable = np.isfinite(floor) & (floor < radius_m)
    depth = np.where(walkable, floor, radius_m).astype(np.float32)
    if sky_cols is not None:  # a doorway to the outside: the wall is missing, the depth has nothing there
        walkable[:, sky_cols] = np.isfinite(floor[:, sky_cols])
        depth[:, sky_cols] = np.where(walkable[:, sky_cols], floor[:, sky_cols], np.nan)
    return walkable, depth


def test_boundary_points_lie_on_the_wall_at_every_column():
    walkable, depth = round_room(3.0)
    pts = walkable_boundary(walkable, depth, CAM)
    assert pts.shape == (CAM.width, 2)
    r = np.hypot(pts[:, 0] - CAM.forward_offset_m, pts[:, 1])
    assert np.allclose(r, 3.0, atol=1e-4)
    bearing = np.degrees(np.arctan2(pts[:, 1], pts[:, 0] - CAM.forward_offset_m))
    # Left to right across the view, beyond the optical centre's half field of view at the image's low corners.
    assert np.all(np.diff(bearing) < 0)
    assert 65.0 <= bearing[0] < 70.0 and -70.0 < bearing[-1] <= -65.0


@pytest.mark.parametrize("radius", [1.3, 3.0, 5.1])
def test_steps_of_a_round_room_are_its_radius_in_every_direction(radius):
    walkable, depth = round_room(radius)
    steps = label_steps(walkable, depth, CAM)
    # The nearest wall point in a 0.3 m half-width corridor lies sqrt(r^2 - 0.3^2) along the line.
    expect = math.floor(math.sqrt(radius**2 - 0.09) / 0.4)
    assert (steps.ahead, steps.left, steps.right) == (expect, expect, expect)
    assert steps.obstacle is None


def test_where_the_depth_has_nothing_the_floor_runs_to_the_range():
    walkable, depth = round_room(2.0, sky_cols=slice(270, 370))  # a gap straight ahead, 100 columns wide
    steps = label_steps(walkable, depth, CAM)
    assert steps.ahead_m == pytest.approx(8.0, abs=0.01) and steps.ahead == 19
    assert steps.left == steps.right == math.floor(math.sqrt(4.0 - 0.09) / 0.4)


def test_named_obstacles_come_from_the_boxes_with_a_ground_point():
    walkable, depth = round_room(4.0)
    objects = [{"class": "chair", "box": [300, 200, 340, 260], "contact": [320.0, 250.0], "ground": [1.8, -0.9],
                "distance_m": 1.85, "pixels": 900},
               {"class": "person", "box": [0, 150, 20, 300], "contact": None, "ground": None, "distance_m": None,
                "pixels": 400}]
    steps = label_steps(walkable, depth, CAM, objects)
    assert steps.obstacle == "chair" and steps.obstacle_side == "right"
    assert steps.obstacle_steps == math.floor(math.hypot(1.6, 0.9) / 0.4)


def test_the_driveable_boundary_of_the_same_room_gives_the_same_steps():
    """The prediction's path (64 columns through the edge's scan) against the truth's, on one room."""
    walkable, depth = round_room(3.0)
    up = walkable[::-1]
    rows = np.where(up.all(axis=0), CAM.height, np.argmin(up, axis=0))
    driveable = rows.reshape(64, 10).min(axis=1) / CAM.height
    truth, pred = label_steps(walkable, depth, CAM), boundary_steps(driveable, CAM)
    for side in ("ahead", "left", "right"):
        assert abs(truth.side(side) - pred.side(side)) <= 1
        assert getattr(pred, f"{side}_m") == pytest.approx(getattr(truth, f"{side}_m"), abs=0.15)


def test_mask_and_depth_must_be_the_cameras_size():
    walkable, depth = round_room(3.0)
    with pytest.raises(ValueError, match="camera"):
        walkable_boundary(walkable[::2, ::2], depth[::2, ::2], CAM)
