"""The along-hallway fusion: odometry drift corrected by intersections, scene blocks and WiFi; paper B's scheme."""

from __future__ import annotations

import numpy as np
import pytest

from hallnav.edge.config import PositioningConfig
from hallnav.edge.positioning import AlongFilter, PaperB, marker_along
from hallnav.shared.mapfile import load_map


@pytest.fixture
def m(default_map_path):
    return load_map(default_map_path)


def drive(f: AlongFilter, m, hallways, scale=0.03, rng=None, scene_every=None, scene_sigma=0.3):
    """Drive each hallway from its start to its end marker with a biased odometer; the error there, per hallway."""
    rng = rng or np.random.default_rng(0)
    errors = []
    for hid in hallways:
        f.enter(hid, 0.0, 0.1)
        true_s, end, step = 0.0, marker_along(m, hid), 0.05
        k = 0
        while true_s < end:
            true_s += step
            f.predict(step * (1 + scale) + rng.normal(0.0, 0.02 * np.sqrt(step)))
            k += 1
            if scene_every and k % scene_every == 0:
                f.correct("scene", true_s + rng.normal(0.0, scene_sigma), scene_sigma)
        errors.append(f.pose().along_m - true_s)   # just before the marker fix
        f.at_marker()
    return errors


def test_odometry_scale_error_is_learnt_from_the_intersection_markers(m):
    hallways = [1, 3, 5, 7, 9, 11, 13, 15]
    raw = [end * 0.03 for end in (marker_along(m, h) for h in hallways)]
    f = AlongFilter(m)
    errors = drive(f, m, hallways)
    assert abs(errors[0]) == pytest.approx(raw[0], rel=0.3)           # the first hallway: odometry alone
    assert np.mean(np.abs(errors[4:])) < 0.4 * np.mean(raw[4:])         # later ones: the scale is known
    assert f.pose().scale == pytest.approx(0.03, abs=0.01)
    assert f.used["intersection"] == len(hallways) and not f.rejected


def test_scene_fixes_bound_the_error_within_a_hallway(m):
    f = AlongFilter(m)
    errors = drive(f, m, [1], scale=0.05, scene_every=40)
    assert abs(errors[0]) < 0.35 and f.used["scene"] > 3
    assert f.pose().sigma_m < 0.5


def test_a_wild_fix_is_rejected_and_counted(m):
    f = AlongFilter(m)
    f.enter(3, 5.0, 0.2)
    assert not f.correct("scene", 25.0, 0.3)
    assert f.rejected["scene"] == 1 and f.pose().along_m == pytest.approx(5.0)
    assert not f.scene(9, 6.0, 0.3, 0.9)                    # a block of another hallway is not a fix here
    assert not f.scene(3, 5.2, 0.3, 0.2)                    # nor an unsure one
    d = m.directed[3]
    far = tuple(np.array(d.point_at(5.0)) + 30.0 * np.array([-np.sin(d.heading_at(5.0)), np.cos(d.heading_at(5.0))]))
    assert not f.wifi(far) and f.rejected["wifi"] == 1       # WiFi that puts the robot off the hallway
    assert f.wifi(tuple(d.point_at(5.5))) and f.pose().along_m > 5.0


def test_pose_is_on_the_map_and_clamped_to_the_hallway(m):
    f = AlongFilter(m)
    assert f.pose() is None
    f.enter(3, 0.0)
    f.predict(-2.0)
    p = f.pose()
    assert p.along_m == 0.0 and p.xy == pytest.approx(tuple(m.directed[3].point_at(0.0)))
    with pytest.raises(ValueError, match="hallway 99 is not in map"):
        f.enter(99, 0.0)
    with pytest.raises(ValueError, match="slip_sigma must be >= 0"):
        PositioningConfig(slip_sigma=-1)


def test_paper_b_corrects_wifi_with_the_scene_every_period(m):
    d = m.directed[3]
    p = PaperB(m, period_s=60.0)
    p.enter(3)
    assert p.along() is None
    p.wifi(tuple(d.point_at(10.0)))
    p.scene(0.0, 3, 8.0)                                   # first correction: WiFi reads 2 m long
    assert p.along() == pytest.approx(8.0)
    p.wifi(tuple(d.point_at(14.0)))
    p.scene(30.0, 3, 14.0)                                 # not due yet: the old offset stays
    assert p.along() == pytest.approx(12.0)
    p.scene(61.0, 3, 14.0)
    assert p.along() == pytest.approx(14.0)
