"""Route executor and obstacle memory (hallnav/edge/control.py), driven by scripted inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.edge.config import ControlConfig
from hallnav.edge.control import APPROACH_TOLERANCE_M, ControlInputs, RouteExecutor
from hallnav.shared.mapfile import load_map
from hallnav.shared.messages import RouteStep

CONTROL = ControlConfig()


@pytest.fixture
def m(small_map_path):
    return load_map(small_map_path)


def route(*steps):
    return [RouteStep(*s) for s in steps]


class Script:
    """Feeds the executor a world: odometry grows with 'follow', yaw with 'turn'."""

    def __init__(self, ex: RouteExecutor):
        self.ex = ex
        self.odom = 0.0
        self.yaw = 0.0
        self.recent: list[int] = []
        self.events: list[tuple[str, str]] = []

    def tick(self, hallway: int | None = None, intersection: bool = False, dt: float = 0.1, drives: bool = True):
        """``drives`` False: the robot does not move this frame (blocked, turning in place)."""
        if hallway is not None:
            self.recent = (self.recent + [hallway])[-6:]
        intent = self.ex.update(ControlInputs(hallway, list(self.recent), intersection, self.odom, self.yaw))
        self.events += intent.events
        if intent.action == "follow" and drives:
            self.odom += 0.8 * dt
        elif intent.action == "turn":
            self.yaw += intent.w * dt
        return intent

    def kinds(self):
        return [k for k, _ in self.events]


def test_executor_runs_follow_approach_turn_follow_arrive(m):
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=False))
    # small map: 1 runs (0,0)->(12,0); 3 runs (12,0)->(12,10): a left turn at intersection 2
    ex.start("m1", route((1, "left"), (3, "none", None)), odometry_m=0.0)
    s = Script(ex)
    for _ in range(30):
        assert s.tick(1).action == "follow"
    assert s.tick(1, intersection=True).mode == "following"  # approach: still driving toward the goal
    assert "intersection" in s.kinds()
    approach = m.intersection_radius(2) + CONTROL.approach_offset_m
    start = s.odom
    while ex.phase == "approach":
        s.tick(1, intersection=True)
    assert s.odom - start == pytest.approx(approach - APPROACH_TOLERANCE_M, abs=0.09)
    assert ex.phase == "turn" and "turn_start" in s.kinds()
    turning = s.tick(1, intersection=True)
    assert turning.action == "turn" and turning.w > 0  # left = counter-clockwise
    for _ in range(10):  # sees the next hallway early: not yet within the turn window
        s.tick(3, intersection=True)
    assert ex.phase == "turn"
    while ex.phase == "turn":
        s.tick(3, intersection=True)
        assert s.yaw < math.pi
    assert s.yaw >= math.pi / 2 - math.radians(CONTROL.turn_confirm_window_deg)
    assert ex.index == 1 and s.kinds()[-1] == "turn_done"
    # right after the turn the robot is still in the square: no new detection yet
    for _ in range(5):
        assert s.tick(3, intersection=True).action == "follow"
    for _ in range(30):
        s.tick(3)
    s.tick(3, intersection=True)  # 2.8 m into a hallway whose end marker is 8.5 m in: a false detection
    assert ex.active and s.kinds()[-1] == "turn_done"
    for _ in range(40):
        s.tick(3)
    s.tick(3, intersection=True)
    assert s.kinds()[-2:] == ["intersection", "arrived"] and not ex.active


def test_an_approach_with_no_way_on_turns_where_it_is(m):
    """Someone stands in the intersection the robot drives into: after the wait, it turns from where it is
    rather than wait for the last metre to the centre; outside an approach nothing happens."""
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=False))
    ex.start("m1", route((1, "left"), (3, "none", None)), odometry_m=0.0)
    s = Script(ex)
    for _ in range(30):
        s.tick(1)
    assert ex.turn_short(s.odom, "no path there") == []           # following: not an approach
    s.tick(1, intersection=True)
    s.tick(1, intersection=True, drives=False)
    assert ex.phase == "approach"
    (kind, detail), = ex.turn_short(s.odom, "no path there")
    assert kind == "recovery" and detail.startswith("turning 1.")
    turning = s.tick(1, intersection=True, drives=False)
    assert ex.phase == "turn" and turning.action == "turn" and turning.w > 0 and "turn_start" in s.kinds()


def drive_into_hallway_3(ex: RouteExecutor, *steps) -> Script:
    """Start the route ``1 -left-> 3 ...``, follow hallway 1 and turn left until hallway 3 is entered."""
    ex.start("m", route((1, "left"), *steps), 0.0)
    s = Script(ex)
    for _ in range(20):
        s.tick(1)
    while ex.index == 0:
        s.tick(3 if ex.phase == "turn" else 1, intersection=True)
    return s


def test_a_missed_end_is_taken_from_odometry_after_a_turn(m):
    ex = RouteExecutor(m, ControlConfig(overdue_m=1.0))
    s = drive_into_hallway_3(ex, (3, "left"), (5, "none"))
    entered = s.odom
    while ex.phase == "follow":
        s.tick(3)  # the network never reports the end of hallway 3
    marker = m.directed[3].length - m.intersection_radius(m.directed[3].end)
    assert s.odom - entered == pytest.approx(marker + 1.0, abs=0.09)
    assert "by odometry" in s.events[[k for k, _ in s.events].index("intersection", 1)][1]



def drive_into_left_turn(ex: RouteExecutor) -> Script:
    """Start route 1 -left-> 3, follow hallway 1, then see its end until the turn begins."""
    ex.start("m", route((1, "left"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(20):
        s.tick(1)
    while ex.phase in ("follow", "approach"):
        s.tick(1, intersection=True)
    return s


def test_turn_ends_by_odometry_when_the_hallway_is_not_recognised(m):
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=True))
    s = drive_into_left_turn(ex)
    while ex.phase == "turn":
        s.tick(None, intersection=True)
    assert s.yaw == pytest.approx(math.pi / 2, abs=0.07) and "by odometry" in s.events[-1][1]


def test_turn_gives_up_with_a_fault_without_odometry_fallback(m):
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=False))
    s = drive_into_left_turn(ex)
    for _ in range(400):
        s.tick(1, intersection=True)
        if ex.phase == "hold":
            break
    assert ex.phase == "hold" and s.kinds()[-1] == "fault"
    assert s.tick(1).action == "stop"


def test_stop_at_counts_odometry_since_the_hallway_was_entered(m):
    ex = RouteExecutor(m, CONTROL)
    s = drive_into_hallway_3(ex, (3, "none", 0.5))
    entered = s.odom
    while ex.active:
        s.tick(3)
    assert s.odom - entered == pytest.approx(0.5 * m.directed[3].length, abs=0.09)
    assert s.kinds()[-1] == "arrived"


def test_straight_through_needs_no_turn(m, tmp_path):
    text = ("map: line\nintersections:\n  - {id: 1, xy: [0, 0]}\n  - {id: 2, xy: [10, 0]}\n  - {id: 3, xy: [20, 0]}\n"
            "hallways:\n  - {ids: [1, 2], from: 1, to: 2, width: 3.0}\n  - {ids: [3, 4], from: 2, to: 3, width: 3.0}\n")
    path = tmp_path / "line.yaml"
    path.write_text(text)
    line = load_map(path)
    ex = RouteExecutor(line, CONTROL)
    ex.start("m", route((1, "straight"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(20):
        s.tick(1)
    while ex.index == 0:
        assert s.tick(1, intersection=True).action == "follow"
    assert s.kinds()[-2:] == ["turn_start", "turn_done"] and s.yaw == 0.0


def test_a_stop_point_the_robot_cannot_reach_ends_the_route_that_far_short(m):
    ex = RouteExecutor(m, CONTROL)
    s = drive_into_hallway_3(ex, (3, "none", 0.5))
    entered = s.odom
    for _ in range(20):
        s.tick(3)
    left = ex.short_of_stop(s.odom)
    assert left == pytest.approx(0.5 * m.directed[3].length - (s.odom - entered), abs=0.09)
    events = ex.arrive_short(s.odom, "no path to the stop point")
    assert [k for k, _ in events] == ["arrived"] and "short of 0.50" in events[0][1] and not ex.active
    assert ex.short_of_stop(s.odom) is None


def test_two_straight_exits_are_told_apart_by_their_heading(tmp_path):
    """A fork: both exits within 45 deg of straight on are "straight"; the robot turns to the one named."""
    text = ("map: fork\nintersections:\n  - {id: 1, xy: [0, 0]}\n  - {id: 2, xy: [12, 0]}\n"
            "  - {id: 3, xy: [22, 7]}\n  - {id: 4, xy: [22, -7]}\nhallways:\n"
            "  - {ids: [1, 2], from: 1, to: 2, width: 3.0}\n  - {ids: [3, 4], from: 2, to: 3, width: 3.0}\n"
            "  - {ids: [5, 6], from: 2, to: 4, width: 3.0}\n")
    path = tmp_path / "fork.yaml"
    path.write_text(text)
    fork = load_map(path)
    assert fork.turn_between(1, 3) == fork.turn_between(1, 5) == "straight"
    for exit_, sign in ((3, 1.0), (5, -1.0)):
        ex = RouteExecutor(fork, ControlConfig(turn_by_odometry=True))
        ex.start("m", route((1, "straight"), (exit_, "none")), 0.0)
        s = Script(ex)
        for _ in range(20):
            s.tick(1)
        s.tick(1, intersection=True)
        while ex.index == 0:
            s.tick(None, intersection=True)
        assert math.copysign(1.0, s.yaw) == sign and abs(s.yaw) == pytest.approx(math.atan2(7, 10), abs=0.07)


def test_a_route_that_starts_the_other_way_turns_round_first(m):
    """The mission service may plan the way back: step 0 is the reverse of where the robot is."""
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=True))
    ex.start("m", route((2, "right"), (8, "none")), 0.0)
    s = Script(ex)
    first = s.tick(1)                                   # localised in 1, the route starts in 2
    assert first.action == "turn" and ex.phase == "turn_back" and s.kinds() == ["turn_start"]
    while ex.phase == "turn_back":
        s.tick(None)
    assert s.yaw == pytest.approx(math.pi, abs=0.07) and s.kinds()[-1] == "turn_done"
    assert s.tick(2).action == "follow"
    ex2 = RouteExecutor(m, CONTROL)                     # localised where the route starts: no turn
    ex2.start("m", route((1, "left"), (3, "none")), 0.0)
    assert Script(ex2).tick(1).action == "follow"


def test_a_replan_that_turns_back_starts_from_where_the_robot_is(m):
    """Blocked 4 m into hallway 1 (12 m), the replan goes back the other way to 2 at 0.75 (9 m along 2, 1 m
    behind the robot): after turning round it stops 1 m on, not 9 m on, nor at the hallway's far end."""
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=True))
    ex.start("m1", route((1, "left"), (3, "none", None)), 0.0, entry_s_m=0.5, entry_sigma_m=0.3)
    s = Script(ex)
    while s.odom < 3.5:
        s.tick(1)
    assert ex.entry_into(1) == pytest.approx((4.0, ex.pose().sigma_m), abs=0.1)
    assert ex.entry_into(3) is None                     # another hallway: where in it, the estimate cannot say
    s_back, sigma = ex.entry_into(2)
    assert s_back == pytest.approx(8.0, abs=0.1) and sigma < 1.0
    ex.start("m2", route((2, "none", 0.75)), s.odom, s_back, sigma)
    at = s.odom
    assert s.tick(1).action == "turn" and ex.phase == "turn_back"
    while ex.phase == "turn_back":
        s.tick(None)
    while "arrived" not in s.kinds() and s.odom - at < 12.0:
        s.tick(2)
    assert "arrived" in s.kinds() and s.odom - at == pytest.approx(1.0, abs=0.15)


def test_a_replan_after_a_late_localisation_keeps_the_distance_driven_into_the_hallway(m):
    """Turned into 3, the localisation still says 1 for a while: the mission service replans from 1, then
    from 3 once it says 3. The second route starts where the robot is in 3 -- the odometry since it drove in
    -- not at 3's start; a route that turns back in 3 does not."""
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=True))
    ex.start("m1", route((1, "left"), (3, "none", 0.9)), 0.0, entry_s_m=0.5, entry_sigma_m=0.3)
    s = Script(ex)
    while s.odom < 3.0:
        s.tick(1)
    while ex.index == 0:
        s.tick(None, intersection=True)
    entered = s.odom
    while s.odom - entered < 2.0:
        s.tick(3)
    assert ex.entry_into(1, s.odom) is None             # the localisation's late hallway: no estimate in it
    ex.start("m2", route((1, "left"), (3, "none", 0.9)), s.odom)
    s.tick(3)
    along, sigma = ex.entry_into(3, s.odom)
    assert along == pytest.approx(s.odom - entered, abs=0.1) and sigma == ex.TURN_SIGMA_M
    ex.start("m3", route((4, "none", 0.5)), s.odom)     # turning back in 3: the odometry says nothing of 3 now
    assert ex.entry_into(3, s.odom) is None


def test_a_u_turn_at_a_dead_end_turns_where_the_end_was_seen(tmp_path):
    """No drive on to a dead end's centre (its end wall); the turn then counts as that far into the way back."""
    text = ("map: stub\nintersections:\n  - {id: 1, xy: [0, 0]}\n  - {id: 2, xy: [12, 0]}\n"
            "  - {id: 3, xy: [12, 10]}\nhallways:\n  - {ids: [1, 2], from: 1, to: 2, width: 3.0}\n"
            "  - {ids: [3, 4], from: 2, to: 3, width: 3.0}\n")
    path = tmp_path / "stub.yaml"
    path.write_text(text)
    stub = load_map(path)
    assert stub.turn_between(3, 4) == "back"
    ex = RouteExecutor(stub, ControlConfig(turn_by_odometry=True))
    ex.start("m", route((3, "back"), (4, "none", 0.5)), 0.0)
    s = Script(ex)
    for _ in range(20):
        s.tick(3)
    seen_at = s.odom
    s.tick(3, intersection=True)
    assert ex.phase == "turn" and s.kinds()[-2:] == ["intersection", "turn_start"] and s.odom == seen_at
    while ex.phase == "turn":
        s.tick(None, intersection=True)
    assert s.yaw == pytest.approx(math.pi, abs=0.07)
    while ex.active:
        s.tick(4)
    skipped = stub.intersection_radius(3) + CONTROL.approach_offset_m
    assert s.odom - seen_at == pytest.approx(0.5 * stub.directed[4].length - skipped, abs=0.09)
    assert s.kinds()[-1] == "arrived"


def test_pause_resume_cancel_mid_turn(m):
    ex = RouteExecutor(m, ControlConfig(turn_by_odometry=False))
    ex.start("m", route((1, "left"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(20):
        s.tick(1)
    while ex.phase != "turn":
        s.tick(1, intersection=True)
    for _ in range(5):
        s.tick(1, intersection=True)
    yaw = s.yaw
    assert ex.pause()
    for _ in range(5):
        assert s.tick(3, intersection=True).action == "stop"
    assert s.yaw == yaw and ex.phase == "turn"
    assert ex.resume()
    assert s.tick(1, intersection=True).action == "turn"
    assert ex.cancel() and not ex.active
    assert s.tick(1).action == "stop"


def test_finish_hallway_holds_at_the_end_then_resumes_into_the_turn(m):
    ex = RouteExecutor(m, CONTROL)
    ex.start("m", route((1, "left"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(10):
        s.tick(1)
    ex.finish_hallway = True
    for _ in range(10):
        assert s.tick(1).action == "follow"  # the hallway is finished, not abandoned
    assert s.tick(1, intersection=True).action == "stop"
    assert ex.phase == "hold" and "link" in ex.hold_reason
    assert s.tick(1, intersection=True).action == "stop"
    assert ex.resume()
    assert s.tick(1, intersection=True).action == "follow" and ex.phase == "approach"


def test_route_check_names_the_fault(m):
    ex = RouteExecutor(m, CONTROL)
    assert "not in map" in ex.check(route((40, "none")))
    assert "does not leave" in ex.check(route((1, "left"), (5, "none")))
    assert "turn from 1 to 3 is left" in ex.check(route((1, "right"), (3, "none")))
    assert "only allowed on the last step" in ex.check(route((1, "left", 0.5), (3, "none")))
    assert ex.check([]) == "route has no steps"
    with pytest.raises(ValueError):
        ex.start("m", route((40, "none")), 0.0)


def test_off_route_is_reported_once_per_step(m):
    ex = RouteExecutor(m, CONTROL)
    ex.start("m", route((1, "left"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(40):
        s.tick(7)
    assert s.kinds().count("off_route") == 1


def test_off_route_waits_until_the_robot_has_driven_since_the_localisation_agreed(m):
    """Stopped before a chair and sweeping in place, the network may say another hallway for seconds:
    the robot has not moved, so it is where it was. Driving on with that localisation is off route."""
    ex = RouteExecutor(m, CONTROL)
    ex.start("m", route((1, "left"), (3, "none")), 0.0)
    s = Script(ex)
    for _ in range(30):  # 2.4 m along hallway 1, localised in it
        s.tick(1)
    for _ in range(60):  # six seconds standing, localised in 7
        s.tick(7, drives=False)
    assert "off_route" not in s.kinds()
    for _ in range(11):  # 0.88 m of driving: not yet the 1 m
        s.tick(7)
    assert "off_route" not in s.kinds()
    for _ in range(3):
        s.tick(7)
    assert s.kinds().count("off_route") == 1


def test_obstacle_memory_bridges_a_dropped_detection_then_forgets_it():
    """A person the network loses for a few frames is still there; gone for good, they are forgotten."""
    from hallnav.edge.config import PerceptionConfig
    from hallnav.edge.memory import ObstacleMemory
    from hallnav.shared.camera import CameraModel

    dt = 0.15
    persist_s = PerceptionConfig().persist_frames * dt
    assert persist_s >= 1.0      # the closed loop measured gaps of about a second (README, "The edge")
    mem = ObstacleMemory(CameraModel(), persist_s=persist_s)
    person = np.array([[1.2, 0.0]])                       # in view, 1.2 m ahead of the robot centre
    assert len(mem.update(0.0, (0.0, 0.0, 0.0), person)) == 1
    t = dt
    while t <= persist_s:                                  # the network reports free floor, the robot stands
        seen = mem.update(t, (0.0, 0.0, 0.0), np.zeros((0, 2)))
        assert len(seen) == 1 and np.allclose(seen[0], person[0], atol=1e-9)
        t += dt
    assert len(mem.update(t + dt, (0.0, 0.0, 0.0), np.zeros((0, 2)))) == 0
    # Stored in the odometry frame: after driving 0.5 m forward it is 0.7 m ahead.
    mem = ObstacleMemory(CameraModel(), persist_s=persist_s)
    mem.update(0.0, (0.0, 0.0, 0.0), person)
    moved = mem.update(dt, (0.5, 0.0, 0.0), np.zeros((0, 2)))
    assert np.allclose(moved, [[0.7, 0.0]], atol=1e-9)
    # Beside the camera's view (the robot turned away), it is kept while near, whatever persist_s says.
    turned = mem.update(10 * persist_s, (0.5, 0.0, math.pi / 2), np.zeros((0, 2)))
    assert len(turned) == 1


def test_obstacle_memory_keeps_what_the_bottom_rows_lose():
    """The network misses a chair's near part for seconds; within near_unseen_m its "free" does not count."""
    from hallnav.edge.memory import ObstacleMemory
    from hallnav.shared.camera import CameraModel

    chair = np.array([[0.55, -0.1]])                        # in the image, 0.25 m ahead of the robot's front
    plain = ObstacleMemory(CameraModel(), persist_s=1.5)
    near = ObstacleMemory(CameraModel(), persist_s=1.5, near_unseen_m=0.6, near_unseen_s=10.0)
    assert plain.in_image(chair).all()                      # so without near_unseen_m "free" clears it
    far = np.array([[1.5, 0.0]])                            # further out the network's word still counts
    for mem in (plain, near):
        mem.update(0.0, (0.0, 0.0, 0.0), np.concatenate([chair, far]))
    left_plain = plain.update(5.0, (0.0, 0.0, 0.0), np.zeros((0, 2)))
    left_near = near.update(5.0, (0.0, 0.0, 0.0), np.zeros((0, 2)))
    assert len(left_plain) == 0
    assert np.allclose(left_near, chair, atol=1e-9)         # the far point is cleared by both
    # ...but not for ever: a ghost of someone who came that close and left goes after near_unseen_s
    assert len(near.update(near.near_unseen_s + 0.5, (0.0, 0.0, 0.0), np.zeros((0, 2)))) == 0


def test_place_arrival_uses_the_fused_position(m):
    """A scene fix that says the robot is further along than odometry does makes it stop sooner."""
    def run(fix: bool) -> float:
        ex = RouteExecutor(m, CONTROL)
        ex.start("m1", route((1, "none", 0.8)), odometry_m=0.0)   # stop at 9.6 m of hallway 1's 12 m
        odom = 0.0
        for k in range(400):
            scene = (1, odom + 1.0, 0.3, 0.9) if fix and k % 5 == 0 and odom > 2.0 else None
            intent = ex.update(ControlInputs(1, [1], False, odom, 0.0, scene=scene))
            if any(kind == "arrived" for kind, _ in intent.events):
                return odom
            # The start could be anywhere along the first hallway: no position until a fix says where.
            assert (ex.pose() is not None) == (fix and odom > 2.0)
            odom += 0.08
        raise AssertionError("never arrived")

    plain, fused = run(False), run(True)
    assert plain == pytest.approx(9.6, abs=0.1)
    assert 8.3 < fused < 9.2        # the fixes pull the estimate about a metre ahead of odometry
