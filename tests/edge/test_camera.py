"""Camera sources: conversion, file, folder, synthetic stall, config selection (hallnav/edge/camera.py)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from hallnav.edge import config as C
from hallnav.edge.camera import CameraError, FolderCamera, SyntheticCamera, VideoFileCamera, make_camera, uyvy_to_rgb
from hallnav.shared.camera import rgb_to_uyvy_1080p


def smooth_image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = (rng.random((360, 640, 3)) * 255).astype(np.uint8)
    return cv2.GaussianBlur(img, (15, 15), 5)


@pytest.mark.parametrize("method, tolerance", [("area", 2.0), ("decimate", 3.0)])
def test_uyvy_1080p_converts_back_to_the_image(method, tolerance):
    rgb = smooth_image()
    out = uyvy_to_rgb(rgb_to_uyvy_1080p(rgb), method=method)
    assert out.shape == (360, 640, 3) and out.dtype == np.uint8
    assert np.abs(out.astype(int) - rgb).mean() < tolerance


def test_uyvy_keeps_colours_apart():
    rgb = np.zeros((360, 640, 3), np.uint8)
    rgb[:, :320] = (220, 30, 30)
    rgb[:, 320:] = (30, 30, 220)
    out = uyvy_to_rgb(rgb_to_uyvy_1080p(rgb))
    assert out[180, 100, 0] > 180 and out[180, 100, 2] < 80
    assert out[180, 500, 2] > 180 and out[180, 500, 0] < 80


def test_uyvy_decimate_takes_pair_3m_and_the_y1_of_pair_3m_plus_1():
    raw = np.random.default_rng(3).integers(0, 256, 1920 * 1080 * 2, dtype=np.uint8)
    pairs = raw.reshape(1080, 960, 4)[1::3]
    want = pairs[:, 0::3].copy()
    want[..., 3] = pairs[:, 1::3, 3]
    expected = cv2.cvtColor(want.reshape(360, 640, 2), cv2.COLOR_YUV2RGB_UYVY)
    for buf in (raw.tobytes(), raw, raw.reshape(1080, 3840), np.stack([raw, raw], 1)[:, 0]):
        assert np.array_equal(uyvy_to_rgb(buf), expected)


def test_uyvy_wrong_size_is_one_clear_error():
    with pytest.raises(ValueError, match="expected 4147200"):
        uyvy_to_rgb(b"\x00" * 100)


def test_folder_camera_plays_images_in_name_order_and_finishes(tmp_path):
    for i, colour in enumerate([(255, 0, 0), (0, 255, 0), (0, 0, 255)]):
        img = np.zeros((720, 1280, 3), np.uint8)
        img[:] = colour  # BGR on disk
        cv2.imwrite(str(tmp_path / f"f{i:02d}.png"), img)
    (tmp_path / "notes.txt").write_text("not an image")
    with FolderCamera(C.FolderCameraConfig(path=str(tmp_path), fps=10)) as cam:
        frames = []
        while len(frames) < 3:
            f = cam.read(timeout=20.0)          # 10 fps; the bound only catches a hang on a loaded machine
            assert f is not None
            frames.append(f)
        assert [tuple(f.rgb[0, 0]) for f in frames] == [(0, 0, 255), (0, 255, 0), (255, 0, 0)]
        assert frames[0].rgb.shape == (360, 640, 3)
        deadline = time.monotonic() + 20.0
        while not cam.finished and time.monotonic() < deadline:
            assert cam.read(timeout=0.3) is None  # nothing after the last image: a None, not a hang
        assert cam.finished


def test_folder_camera_missing_or_empty(tmp_path):
    with pytest.raises(CameraError, match="no such folder"):
        FolderCamera(C.FolderCameraConfig(path=str(tmp_path / "nope"))).connect()
    with pytest.raises(CameraError, match="no images"):
        FolderCamera(C.FolderCameraConfig(path=str(tmp_path))).connect()


def test_video_file_camera_reads_frames(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 360))
    assert writer.isOpened()
    for i in range(5):
        img = np.full((360, 640, 3), 40 * i, np.uint8)
        writer.write(img)
    writer.release()
    with VideoFileCamera(C.FileCameraConfig(path=str(path), fps=10)) as cam:
        seen = []
        for _ in range(5):
            f = cam.read(timeout=2.0)
            assert f is not None
            seen.append(int(f.rgb.mean()))
        assert seen == sorted(seen) and seen[-1] > seen[0]
        assert cam.read(timeout=0.3) is None


def test_video_file_that_is_not_a_video(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(CameraError, match="not a video"):
        VideoFileCamera(C.FileCameraConfig(path=str(bad))).connect()


def test_reader_keeps_only_the_newest_frame():
    cam = SyntheticCamera(make=lambda n: np.full((360, 640, 3), n % 256, np.uint8), fps=100, uyvy=False)
    with cam:
        time.sleep(0.3)  # ~30 frames produced, none read
        f = cam.read(timeout=1.0)
        assert f is not None and f.seq >= 10 and cam.overwritten >= 10
        g = cam.read(timeout=1.0)
        assert g.seq > f.seq  # never the same frame twice


def test_stalled_camera_read_returns_none_within_the_timeout():
    cam = SyntheticCamera(fps=50, uyvy=False)
    with cam:
        assert cam.read(timeout=1.0) is not None
        cam.stall()
        time.sleep(0.05)
        cam.read(timeout=0.0)  # drain the last frame made before the stall
        t0 = time.monotonic()
        assert cam.read(timeout=0.2) is None
        assert 0.15 < time.monotonic() - t0 < 0.5
        cam.unstall()
        assert cam.read(timeout=1.0) is not None


def test_synthetic_uyvy_path_reports_its_conversion_time():
    with SyntheticCamera(make=lambda n: smooth_image(1), fps=50, uyvy=True) as cam:
        f = cam.read(timeout=3.0)
        assert f is not None and f.convert_ms > 0 and f.rgb.shape == (360, 640, 3)


def test_make_camera_follows_the_config_type(tmp_path):
    from hallnav.shared.config import build

    cfg = build(C.EdgeConfig, {"camera": {"type": "folder", "path": str(tmp_path)}}, "edge")
    assert isinstance(make_camera(cfg.camera), FolderCamera)
    with pytest.raises(CameraError, match="needs the simulator"):
        make_camera(C.SimCameraConfig())
    v4l2 = make_camera(C.V4L2CameraConfig(device="/dev/hallnav-no-such-camera"))
    with pytest.raises(CameraError, match="cannot open V4L2 device"):
        v4l2.connect()


def test_gstreamer_without_gstreamer_support_is_one_clear_error():
    from hallnav.edge.camera import GStreamerCamera

    if any("GStreamer" in line and "YES" in line for line in cv2.getBuildInformation().splitlines()):
        pytest.skip("this OpenCV has GStreamer")
    with pytest.raises(CameraError, match="built without GStreamer"):
        GStreamerCamera(C.GStreamerCameraConfig()).connect()
