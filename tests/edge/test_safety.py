"""The safety rules, each on its own, then combined (hallnav/edge/safety.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.edge.config import SafetyConfig
from hallnav.edge.safety import (
    ESTOP,
    OK,
    SLOW,
    STOP,
    EStopLatch,
    LinkGuard,
    Safety,
    TeleopGate,
    combine,
    free_distance,
    free_distances,
    max_safe_speed,
    obstacle_rule,
    stale_rule,
    stopping_distance,
)

CFG = SafetyConfig(decel_mps2=1.0, latency_s=0.25, stop_margin_m=0.3, robot_width_m=0.6, side_margin_m=0.15,
                   slow_zone_m=1.0, creep_mps=0.1)


def test_stopping_distance_is_the_design_formula():
    v = 0.8
    assert stopping_distance(v, CFG) == pytest.approx(v * v / 2.0 + v * 0.25 + 0.3)
    assert stopping_distance(0.0, CFG) == pytest.approx(0.3)


def test_max_safe_speed_inverts_the_stopping_distance():
    for free in (0.5, 1.0, 2.5, 6.0):
        v = max_safe_speed(free, CFG)
        assert stopping_distance(v, CFG) == pytest.approx(free)
    assert max_safe_speed(0.2, CFG) == 0.0


def test_free_distance_straight_counts_only_the_corridor():
    pts = np.array([[3.0, 0.0], [1.0, 1.0], [2.0, -0.44], [0.5, 0.46]])
    # half width 0.45: (2.0, -0.44) is inside, (0.5, 0.46) and (1, 1) are not
    assert free_distance(pts, 0.45, 0.0, front_m=0.3) == pytest.approx(2.0 - 0.3)
    assert free_distance(np.zeros((0, 2)), 0.45, max_range=9.0) == 9.0


def test_free_distance_along_an_arc():
    r = 2.0  # left turn, centre (0, 2)
    phi = math.radians(60)
    on_arc = np.array([[r * math.sin(phi), r - r * math.cos(phi)]])
    assert free_distance(on_arc, 0.3, 1.0 / r) == pytest.approx(r * phi, rel=1e-6)
    # the same point is off a straight path and off a right turn
    assert free_distance(on_arc, 0.3, 0.0, max_range=20.0) == 20.0
    assert free_distance(on_arc, 0.3, -1.0 / r, max_range=20.0) == 20.0
    mirrored = on_arc * np.array([1.0, -1.0])
    assert free_distance(mirrored, 0.3, -1.0 / r) == pytest.approx(r * phi, rel=1e-6)


def test_obstacle_rule_stop_slow_ok():
    v = 0.8
    d = stopping_distance(v, CFG)
    stop = obstacle_rule(d - 0.01, v, CFG, v_max=1.0)
    assert stop.state == STOP and stop.v_limit == 0.0 and stop.turn_allowed
    slow = obstacle_rule(d + 0.3, v, CFG, v_max=1.0)
    assert slow.state == SLOW and CFG.creep_mps <= slow.v_limit < v
    assert obstacle_rule(20.0, v, CFG, v_max=1.0).state == OK


def test_obstacle_rule_hysteresis_holds_a_stop():
    d0 = stopping_distance(0.0, CFG)
    assert obstacle_rule(d0 + 0.05, 0.0, CFG, 1.0, was_stopped=True).state == STOP
    assert obstacle_rule(d0 + 0.05, 0.0, CFG, 1.0, was_stopped=False).state != STOP


def test_stale_rule_after_three_frame_periods():
    period = 0.1
    assert stale_rule(10.0, 9.75, period, CFG).state == OK
    late = stale_rule(10.0, 9.69, period, CFG)
    assert late.state == STOP and not late.turn_allowed and "stale" in late.reason
    assert stale_rule(10.0, None, period, CFG).state == STOP


def test_estop_latches_until_reset():
    latch = EStopLatch()
    assert latch.trigger("button")
    assert not latch.trigger("again")
    assert latch.verdict().state == ESTOP and "button" in latch.verdict().reason
    assert latch.reset()
    assert latch.verdict().state == OK
    assert not latch.reset()


def test_link_guard_stop_policy_holds_until_resume_after_return():
    g = LinkGuard("stop")
    assert g.update(True, moving=False) is None
    assert g.update(False, moving=True) == "link_lost"
    assert g.verdict().state == STOP
    ok, why = g.resume()
    assert not ok and "down" in why
    assert g.update(True, moving=False) == "link_restored"
    assert g.verdict().state == STOP  # back, but still waiting for resume
    assert g.resume() == (True, "")
    assert g.verdict().state == OK


def test_link_guard_idle_loss_and_finish_hallway_policy():
    g = LinkGuard("stop")
    g.update(True, False)
    assert g.update(False, moving=False) == "link_lost"
    assert g.verdict().state == OK  # not moving: nothing to stop
    f = LinkGuard("finish_hallway")
    f.update(True, False)
    f.update(False, moving=True)
    assert f.verdict().state == OK and f.wants_finish_hallway


def test_teleop_expires_without_fresh_deadman():
    t = TeleopGate(0.5)
    t.update(0.3, 0.1, deadman=True, now=1.0)
    assert t.current(1.4) == (0.3, 0.1)
    assert t.current(1.6) is None
    assert t.verdict(1.6).state == STOP
    t.update(0.3, 0.1, deadman=True, now=1.7)
    assert t.verdict(1.8).state == OK
    t.update(0.3, 0.1, deadman=False, now=1.9)
    assert t.current(1.9) is None and not t.engaged


def test_combine_takes_the_most_restrictive():
    from hallnav.edge.safety import Verdict

    d = combine([Verdict("a"), Verdict("b", SLOW, "slow", v_limit=0.4), Verdict("c", STOP, "wall", 0.0, True)])
    assert d.state == STOP and d.v_limit == 0.0 and d.turn_allowed
    assert d.apply(0.5, 0.3) == (0.0, 0.3)
    d2 = combine([Verdict("a", SLOW, "s", v_limit=0.4)])
    assert d2.apply(0.8, -0.2) == (0.4, -0.2)


def test_safety_emits_one_stop_and_one_clear_event_per_episode():
    s = Safety(CFG, period_s=0.1, v_max=1.0)
    far = np.array([[8.0, 0.0]])
    near = np.array([[0.5, 0.0]])
    kinds = []
    for t, pts in [(0.0, far), (0.1, near), (0.2, near), (0.3, far)]:
        free = s.free_ahead(pts, 0.5, 0.0)
        _, events = s.evaluate(t, free, 0.5, last_prediction_at=t, moving=True)
        kinds += [k for k, _ in events]
    assert kinds == ["safety_stop", "safety_clear"]
    assert s.trigger_estop("test") == [("estop", "test")]
    d, _ = s.evaluate(0.4, 8.0, 0.0, 0.4, moving=True)
    assert d.state == ESTOP and d.apply(0.5, 0.5) == (0.0, 0.0)


def _free_distance_one_path(pts, half_width, curvature, front_m, max_range):
    """The corridor rule written out for one path, point by point: what free_distances must agree with."""
    best = math.inf
    for x, y in pts:
        if abs(curvature) < 1e-3:
            inside, along = abs(y) <= half_width and x > 0.0, x
        else:
            radius = 1.0 / curvature
            theta = math.atan2(y - radius, x)
            phi = (theta + math.pi / 2.0 if radius > 0 else math.pi / 2.0 - theta) % (2.0 * math.pi)
            inside = abs(math.hypot(x, y - radius) - abs(radius)) <= half_width and phi < math.pi
            along = abs(radius) * phi
        if inside:
            best = min(best, along)
    return max_range if best == math.inf else max(0.0, min(max_range, best - front_m))


def test_free_distances_for_many_paths_agree_with_each_path_alone():
    rng = np.random.default_rng(7)
    curvatures = [0.0, 5e-4, -5e-4, 0.3, -0.3, 1.0, -2.5, 6.0, -6.0]
    for _ in range(40):
        pts = rng.normal(size=(int(rng.integers(1, 80)), 2)) * 1.5
        got = free_distances(pts, 0.45, curvatures, front_m=0.3, max_range=8.0)
        want = [_free_distance_one_path(pts, 0.45, c, 0.3, 8.0) for c in curvatures]
        assert got == pytest.approx(want, abs=1e-9)
        assert [free_distance(pts, 0.45, c, 0.3, 8.0) for c in curvatures] == got.tolist()
    assert free_distances(np.zeros((0, 2)), 0.45, curvatures, max_range=9.0).tolist() == [9.0] * len(curvatures)


def test_guide_mode_s_walkable_floor_is_a_second_source_that_only_adds_stops():
    """A floor that ends 0.8 m ahead (a drop, a carpet edge the boundary calls driveable) stops the robot in
    guide mode, named as the walkable rule; a boundary stop is never lifted by a free walkable floor."""
    from hallnav.edge.guide.detect import walkable_points
    from hallnav.edge.guide.steps import NamedObstacle, obstacle_points
    from hallnav.edge.perception import Projector
    from hallnav.shared.camera import CameraModel

    projector = Projector(CameraModel())
    walk = np.zeros((90, 160))
    walk[:, :40] = walk[:, 120:] = 1.0                    # the sides walkable as far as the camera sees
    up = next(r for r in range(90) if projector.ground(320.0, 360 - (r + 0.5) * 4.0)[0] > 0.8)   # rows up
    walk[90 - up:, 40:120] = 1.0                          # the middle: the floor ends 0.8 m ahead
    pts = obstacle_points(walkable_points(walk, projector), (), projector.max_range_m)
    assert 0 < len(pts) <= 80 and np.hypot(pts[:, 0], pts[:, 1]).max() < 2.0   # no point at the range
    chair = obstacle_points(None, (NamedObstacle("chair", 3.0, 0.1),), 8.0)
    assert chair.tolist() == [[3.0, 0.1]]

    s = Safety(CFG, period_s=0.05, v_max=1.0)
    far = np.array([[8.0, 0.0]])
    v = 0.45
    walkable = s.free_ahead(pts, v, 0.0)
    assert 0.4 < walkable < 0.51 < stopping_distance(v, CFG)       # from the robot's front (0.3 m ahead)
    d, events = s.evaluate(0.0, s.free_ahead(far, v, 0.0), v, 0.0, moving=True, walkable_free_m=walkable)
    assert d.state == STOP and d.apply(v, 0.2) == (0.0, 0.2)
    assert [k for k, _ in events] == ["safety_stop"] and events[0][1].startswith("walkable floor ends: free")
    d, events = s.evaluate(0.05, s.free_ahead(far, v, 0.0), v, 0.05, moving=True, walkable_free_m=8.0)
    assert d.state == OK and events == [("safety_clear", "walkable clear")]
    near = np.array([[0.6, 0.0]])
    d, _ = s.evaluate(0.1, s.free_ahead(near, v, 0.0), v, 0.1, moving=True, walkable_free_m=8.0)
    assert d.state == STOP and d.reason.startswith("obstacle:")
    d, events = s.evaluate(0.15, 8.0, v, 0.15, moving=True)            # guide mode off: the boundary alone
    assert d.state == OK
