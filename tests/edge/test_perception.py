"""Filters, projection and the inference worker (hallnav/edge/perception.py)."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from hallnav.edge.perception import (
    InferenceWorker,
    IntersectionFilter,
    LocalisationFilter,
    PerceptionPipeline,
    Projector,
)
from hallnav.shared.camera import CameraModel


def probs_for(hid: int, conf: float) -> np.ndarray:
    p = np.full(64, (1.0 - conf) / 63.0)
    p[hid] = conf
    return p


def test_confidence_gate_ignores_unsure_frames():
    f = LocalisationFilter(0.6, 10)
    assert f.update(probs_for(7, 0.9)) == (7, pytest.approx(0.9), 7)
    raw, conf, filtered = f.update(probs_for(9, 0.5))
    assert raw == 9 and filtered == 7  # below the gate: not counted
    assert f.recent(5) == [7]


def test_mode_of_the_last_window_with_recency_tie_break():
    f = LocalisationFilter(0.6, 10)
    for _ in range(6):
        f.update(probs_for(3, 0.95))
    for _ in range(4):
        f.update(probs_for(4, 0.95))
    assert f.filtered == 3
    f.update(probs_for(4, 0.95))  # window: 5x3, 5x4 -> tie, most recent wins
    assert f.filtered == 4
    for _ in range(10):
        f.update(probs_for(4, 0.95))
    assert f.filtered == 4 and len(f.history) == 10


def test_hallway_zero_is_never_a_localisation():
    f = LocalisationFilter(0.6, 10)
    f.update(probs_for(0, 0.99))
    assert f.filtered is None


def test_intersection_needs_consecutive_frames():
    f = IntersectionFilter(0.5, 2)
    assert [f.update(p) for p in (0.9, 0.2, 0.9, 0.8, 0.7, 0.1)] == [False, False, False, True, True, False]


def test_projection_round_trips_through_the_camera_model():
    cam = CameraModel()
    proj = Projector(cam, max_range_m=8.0)
    fractions = np.linspace(0.05, 0.45, 64)
    scan = proj.scan(fractions)
    assert scan.hit.all()
    u, v = cam.ground_to_pixel(scan.xy[:, 0], scan.xy[:, 1])
    np.testing.assert_allclose(u, np.arange(64) * 10 + 5, atol=1e-6)
    np.testing.assert_allclose(v, 360 * (1 - fractions), atol=1e-6)
    assert np.all(np.diff(scan.bearing) < 0)  # column 0 is on the left (+ bearing)


def test_a_wall_two_metres_ahead_is_two_metres_in_the_scan():
    cam = CameraModel()
    proj = Projector(cam)
    fractions = np.ones(64)  # free to the horizon
    for k in (31, 32):
        u = 10 * k + 5
        # the floor row under column k where the floor meets a wall at x = 2 m
        ys = np.linspace(-1.0, 1.0, 20001)
        us, vs = cam.ground_to_pixel(np.full_like(ys, 2.0), ys)
        j = int(np.argmin(np.abs(us - u)))
        fractions[k] = 1.0 - vs[j] / 360.0
    scan = proj.scan(fractions)
    assert scan.hit.sum() == 2
    np.testing.assert_allclose(scan.xy[scan.hit][:, 0], 2.0, atol=0.01)
    assert not scan.hit[0] and scan.range[0] == 8.0


def test_goal_bearing_left_right_centre():
    proj = Projector(CameraModel())
    assert proj.goal_bearing(np.array([0.5, 0.4])) == pytest.approx(0.0, abs=0.01)
    assert proj.goal_bearing(np.array([0.25, 0.4])) > 0.3
    assert proj.goal_bearing(np.array([0.75, 0.4])) < -0.3


def test_pipeline_produces_filtered_scan_and_goal():
    from hallnav.edge.perception import OracleRaw

    pipe = PerceptionPipeline(CameraModel(), 0.6, 10, 0.5, 2)
    raw = OracleRaw(probs_for(5, 0.99), np.full(64, 0.3), 0.9, np.array([0.5, 0.4]))
    p1 = pipe.process(raw, 1, 0, 10.0, 0.0)
    p2 = pipe.process(raw, 2, 0, 10.0, 0.1)
    assert p1.hallway_filtered == 5 and not p1.intersection_detected and p2.intersection_detected
    assert p2.scan.hit.all() and abs(p2.goal_bearing) < 0.01


class _Slow:
    def __init__(self):
        self.release = threading.Event()
        self.calls = 0

    def infer(self, frame):
        self.calls += 1
        self.release.wait(5.0)
        return "raw", 1.0


def test_worker_never_blocks_the_loop_and_drops_while_busy():
    src = _Slow()
    w = InferenceWorker(src)
    try:
        assert w.offer("f1")
        t0 = time.monotonic()
        assert w.poll(0.1) is None
        assert time.monotonic() - t0 < 0.5
        assert not w.offer("f2") and w.dropped == 1
        src.release.set()
        got = w.poll(2.0)
        assert got == ("f1", "raw", 1.0)
        assert w.offer("f3")
    finally:
        src.release.set()
        w.close()


def test_worker_reports_errors_and_carries_on():
    class Bad:
        def infer(self, frame):
            raise ValueError("bad frame")

    w = InferenceWorker(Bad())
    try:
        w.offer("x")
        assert w.poll(2.0) is None
        deadline = time.monotonic() + 2
        while w.errors == 0 and time.monotonic() < deadline:
            w.poll(0.1)
        assert w.errors == 1 and "bad frame" in w.last_error
        assert w.offer("y")
    finally:
        w.close()


def test_oracle_answers_the_hallway_it_faces_inside_an_intersection(default_map_path):
    from types import SimpleNamespace

    from hallnav.edge.perception import SimOraclePerception
    from hallnav.shared.mapfile import load_map

    m = load_map(default_map_path)
    oracle = SimOraclePerception(m)
    labels = SimpleNamespace(hallway=None, driveable=np.full(64, 0.4), intersection=1, goal=None)
    truth = SimpleNamespace(intersection_id=2)
    # hallways leaving intersection 2 (18, 0): 3 east, 2 west, 17 north
    frame = SimpleNamespace(labels=labels, pose=(18.0, 0.0, math.pi / 2 + 0.1), extra={"truth": truth})
    raw, _ = oracle.infer(frame)
    assert int(np.argmax(raw.hallway_probs)) == 17
