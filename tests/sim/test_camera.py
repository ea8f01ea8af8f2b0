"""The camera model: intrinsics, the ground homography the edge uses, serialisation, UYVY."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.shared.camera import CameraModel, rgb_to_uyvy_1080p


def test_intrinsics_give_the_documented_field_of_view():
    cam = CameraModel()
    K = cam.intrinsics()
    assert K[0, 0] == pytest.approx(320.0 / math.tan(math.radians(65.0)))
    assert 2 * math.degrees(math.atan((cam.width / 2) / K[0, 0])) == pytest.approx(130.0)
    assert (K[0, 2], K[1, 2]) == ((cam.width - 1) / 2, (cam.height - 1) / 2)
    assert cam.vfov_deg == pytest.approx(100.68, abs=0.01)


def test_homography_matrix_agrees_with_ray_casting_and_inverts():
    cam = CameraModel()
    H = cam.ground_homography()
    v, u = np.mgrid[200:360:7, 0:640:13].astype(float)
    x, y = cam.pixel_to_ground(u, v)
    p = np.stack([u, v, np.ones_like(u)], -1) @ H.T
    assert np.allclose(p[..., 0] / p[..., 2], x, atol=1e-9)
    assert np.allclose(p[..., 1] / p[..., 2], y, atol=1e-9)
    u2, v2 = cam.ground_to_pixel(x, y)
    assert np.allclose(u2, u, atol=1e-6) and np.allclose(v2, v, atol=1e-6)


def test_ground_points_are_where_geometry_says():
    cam = CameraModel(mount_height_m=0.5, pitch_deg=0.0, forward_offset_m=0.2)
    # Level camera: the row 0.5 m * f / 2 m below the centre meets the floor 2 m ahead of the lens.
    f = cam.focal_px
    x, y = cam.pixel_to_ground((cam.width - 1) / 2, (cam.height - 1) / 2 + f * 0.5 / 2.0)
    assert float(x) == pytest.approx(2.2) and float(y) == pytest.approx(0.0, abs=1e-12)
    # A point to the left (+y) appears left of centre.
    u, _ = cam.ground_to_pixel(3.0, 1.0)
    assert u < (cam.width - 1) / 2


def test_above_the_horizon_is_nan():
    cam = CameraModel()
    x, y = cam.pixel_to_ground([100, 100], [0, cam.horizon_row - 0.5])
    assert np.all(np.isnan(x)) and np.all(np.isnan(y))
    x, _ = cam.pixel_to_ground(100, cam.horizon_row + 1)
    assert np.isfinite(x)
    u, v = cam.ground_to_pixel(-1.0, 0.0)  # behind the camera
    assert np.isnan(u) and np.isnan(v)


def test_dict_round_trip_and_errors():
    cam = CameraModel(pitch_deg=8.0, mount_height_m=0.6)
    assert CameraModel.from_dict(cam.to_dict()) == cam
    with pytest.raises(ValueError, match="unknown camera key 'fov'"):
        CameraModel.from_dict({"fov": 120})
    with pytest.raises(ValueError, match="hfov_deg"):
        CameraModel(hfov_deg=190.0)
    with pytest.raises(ValueError, match="mount_height_m"):
        CameraModel(mount_height_m=-1.0)


def test_uyvy_1080p_round_trips_through_opencv():
    import cv2

    rng = np.random.default_rng(0)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (360, 640, 3), dtype=np.uint8), (9, 9), 3)
    buf = rgb_to_uyvy_1080p(rgb)
    assert isinstance(buf, bytes) and len(buf) == 1920 * 1080 * 2
    back = cv2.cvtColor(np.frombuffer(buf, np.uint8).reshape(1080, 1920, 2), cv2.COLOR_YUV2RGB_UYVY)
    ref = cv2.resize(rgb, (1920, 1080), interpolation=cv2.INTER_LINEAR)
    assert np.abs(back.astype(int) - ref.astype(int)).mean() < 3.0
    with pytest.raises(ValueError, match="uint8"):
        rgb_to_uyvy_1080p(np.zeros((360, 640), np.uint8))
