"""Local planning (hallnav/edge/costmap.py, hallnav/edge/pursuit.py): costmap layers, A* + pure pursuit, recoveries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.edge.config import ControlConfig, PlannerConfig, SafetyConfig
from hallnav.edge.costmap import RollingCostmap
from hallnav.edge.pursuit import BLOCKED, LOOKING, ROTATING, TRACKING, WAITING, LocalController

SAFETY = SafetyConfig()
CONTROL = ControlConfig()
PLANNER = PlannerConfig()
POSE = (0.0, 0.0, 0.0)


def walls(half_width: float = 1.5, start: float = -4.5, length: float = 9.0, step: float = 0.05) -> np.ndarray:
    xs = np.arange(start, length, step)
    return np.concatenate([np.stack([xs, np.full_like(xs, half_width)], 1),
                           np.stack([xs, np.full_like(xs, -half_width)], 1)])


def fan(max_range: float = 8.0, hfov_deg: float = 130.0) -> np.ndarray:
    a = np.radians(np.linspace(-hfov_deg / 2, hfov_deg / 2, 64))
    return np.stack([max_range * np.cos(a), max_range * np.sin(a)], 1)


def disc(x: float, y: float, r: float = 0.25, n: int = 24) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([x + r * np.cos(a), y + r * np.sin(a)], 1)


def controller(**planner) -> LocalController:
    return LocalController(PlannerConfig(**planner), CONTROL, SAFETY)


def test_costmap_layers_lethal_inflation_unknown():
    cm = RollingCostmap(PLANNER, lethal_m=SAFETY.corridor_half_width_m + PLANNER.lethal_margin_m)
    cm.update(POSE, disc(2.0, 0.0, 0.01, 1), fan())
    at = lambda x, y: float(cm.cost[cm.to_cell((x, y))])  # noqa: E731
    assert math.isinf(at(2.0, 0.0)) and math.isinf(at(2.0, 0.4))           # inside the corridor's half width
    near, far = at(2.0, 0.55), at(2.0, 1.2)
    assert 1.0 < far < near < math.inf                                      # inflation falls off
    assert far == pytest.approx(1.0 + PLANNER.path_bias)                    # beyond it: seen floor
    assert math.isinf(at(-2.0, 0.0)) and cm.lethal[cm.to_cell((-2.0, 0.0))]  # behind: unseen, not planned
    assert np.all(cm.cost >= 1.0)                                           # octile stays admissible
    priced = RollingCostmap(PlannerConfig(unknown_cost=1.0), lethal_m=0.47)  # or priced
    priced.update(POSE, np.zeros((0, 2)), fan())
    assert priced.cost[priced.to_cell((-2.0, 0.0))] == pytest.approx(2.0 + PLANNER.path_bias)


def test_costmap_follows_the_robot_and_keeps_what_it_saw():
    cm = RollingCostmap(PLANNER, lethal_m=0.47)
    cm.update(POSE, np.zeros((0, 2)), fan(4.0))
    seen_at = (3.0, 0.0)
    assert cm.seen[cm.to_cell(seen_at)]
    origin = cm.origin.copy()
    cm.update((3.0, 0.0, 0.0), np.zeros((0, 2)), None)                      # moved: the window shifted
    assert not np.allclose(cm.origin, origin)
    assert cm.seen[cm.to_cell(seen_at)]                                     # ...and still knows that floor
    assert cm.to_cell((3.0, 0.0)) in [(r, c) for r in range(cm.n // 2 - 1, cm.n // 2 + 2)
                                     for c in range(cm.n // 2 - 1, cm.n // 2 + 2)]


def test_the_local_goal_is_one_the_robot_can_reach():
    """A ring of chairs 3 m ahead leaves a free pocket inside it, straight on: no way leads into it. The
    goal is the first candidate the robot can reach (beside the ring), and the robot drives; a goal in
    the pocket would leave it waiting for a way that never opens."""
    a = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    ring = np.stack([3.0 + np.cos(a), np.sin(a)], 1)
    obstacles = np.concatenate([walls(2.5), ring])
    cm = RollingCostmap(PLANNER, lethal_m=SAFETY.corridor_half_width_m)
    cm.update(POSE, obstacles, fan())
    candidates = np.array([[3.0, 0.0], [3.0, 0.3], [2.0, 1.2]])
    pocket, beside = cm.to_cell((3.0, 0.0)), cm.to_cell((2.0, 1.2))
    assert not cm.lethal[pocket] and not cm.lethal[beside]
    assert cm.free_goal(candidates) == pocket                                   # free, but walled in
    assert cm.free_goal(candidates, reachable_from=cm.to_cell((0.0, 0.0))) == beside
    lc = controller()
    lc.observe(POSE, obstacles, fan())
    m = lc.follow(0.0, POSE, 0.0, 0.8, 0.8)
    assert m.state == TRACKING and m.path is not None and abs(m.path[-1][1]) > 1.0


def test_a_group_wider_than_the_goal_candidates_is_passed_beside_it_and_a_row_across_is_waited_for():
    """Tables 2.8 m wide in a 6 m hallway cover every goal candidate: the goal becomes the reachable floor
    nearest the one wanted, beside them. A row of chairs from wall to wall is no such case: the robot waits."""
    xs, ys = np.arange(1.0, 3.55, 0.05), np.arange(-1.4, 1.45, 0.05)
    block = np.array([(x, y) for x in xs for y in ys if x in (xs[0], xs[-1]) or abs(y) > 1.37])
    lc = controller()
    lc.observe(POSE, np.concatenate([walls(3.0), block]), fan(hfov_deg=170.0))   # the floor beside them seen
    m = lc.follow(0.0, POSE, 0.0, 0.8, 0.8)
    assert m.state in (TRACKING, ROTATING) and np.abs(m.path[:, 1]).max() > 1.8 and m.path[-1][0] > 2.0
    across = controller()
    across.observe(POSE, np.concatenate([walls(1.5), np.stack([np.full_like(ys, 1.2), ys * 1.1], 1)]),
                   fan(hfov_deg=170.0))
    assert across.follow(0.0, POSE, 0.0, 0.8, 0.0).state == WAITING


def test_heads_for_the_goal_in_a_clear_hallway():
    lc = controller()
    lc.observe(POSE, walls(), fan())
    m = lc.follow(0.0, POSE, 0.0, CONTROL.cruise_mps, CONTROL.cruise_mps)
    assert m.state == TRACKING and m.v == pytest.approx(CONTROL.cruise_mps) and abs(m.w) < 0.05
    assert m.path is not None and np.hypot(*(m.path[-1] - m.path[0])) > 2.5
    left = controller()
    left.observe(POSE, walls(), fan())
    assert left.follow(0.0, POSE, math.radians(25), 0.8, 0.8).w > 0.05


def test_goes_around_a_person_when_there_is_room_and_keeps_the_corridor_clear():
    lc = controller()
    person = disc(2.0, 0.1)
    lc.observe(POSE, np.concatenate([walls(2.0), person]), fan())
    m = lc.follow(0.0, POSE, 0.0, 0.8, 0.8)
    assert m.state == TRACKING and abs(m.w) > 0.05
    gap = np.min(np.hypot(m.path[:, None, 0] - person[None, :, 0], m.path[:, None, 1] - person[None, :, 1]))
    assert gap > SAFETY.corridor_half_width_m                               # the path passes outside the corridor


def test_a_path_behind_the_robot_turns_in_place_first():
    lc = controller()
    lc.observe(POSE, walls(), fan(hfov_deg=359.0))                          # it has looked round
    m = lc.follow(0.0, POSE, math.radians(150), 0.8, 0.0)
    assert m.state == ROTATING and m.v == 0.0 and m.w > 0.0


def test_tight_arcs_are_driven_slower():
    lc = controller(rotate_to_heading_deg=80.0)
    lc.observe(POSE, np.zeros((0, 2)), fan())
    straight = lc.follow(0.0, POSE, 0.0, 0.8, 0.8)
    lc.reset()
    bend = lc.follow(0.0, POSE, math.radians(55), 0.8, 0.8)
    assert bend.state == TRACKING and bend.v < straight.v and bend.w > 0.0


def test_someone_close_beside_the_front_slows_the_robot_along_the_same_arc():
    """Regulated by proximity: a person beside the front, 0.2 m from the body: the speed scales with
    the gap (0.2 / slow_near_m); one behind the robot's centre, or beyond slow_near_m, does not slow it."""
    hallway = walls(2.0)
    for where, slowed in [((0.2, 0.75), True), ((-0.3, 0.75), False), ((0.2, 1.2), False)]:
        person = disc(*where)
        obstacles = np.concatenate([hallway, person])
        for near in (PLANNER.slow_near_m, 0.0):
            lc = controller(slow_near_m=near)
            lc.observe(POSE, obstacles, fan())
            m = lc.follow(0.0, POSE, math.radians(-10), 0.8, 0.8, obstacles=obstacles)
            free = controller(slow_near_m=0.0)
            free.observe(POSE, obstacles, fan())
            ref = free.follow(0.0, POSE, math.radians(-10), 0.8, 0.8, obstacles=obstacles)
            assert m.state == ref.state == TRACKING
            gap = np.min(np.hypot(person[:, 0], person[:, 1])) - SAFETY.robot_width_m / 2
            if slowed and near > 0.0:
                assert m.v == pytest.approx(ref.v * gap / near) and m.w / m.v == pytest.approx(ref.w / ref.v)
            else:
                assert (m.v, m.w) == pytest.approx((ref.v, ref.w))


def test_no_path_waits_then_looks_then_reports_blocked_once():
    lc = controller(wait_s=2.0, blocked_report_s=6.0, look_deg=30.0)
    ys = np.arange(-1.5, 1.5, 0.05)
    across = np.stack([np.full_like(ys, 1.2), ys], 1)                       # furniture across the hallway
    lc.observe(POSE, np.concatenate([walls(1.5), across]), fan())
    states, events, yaw = [], [], 0.0
    for k in range(60):
        t = k * 0.15
        m = lc.follow(t, (0.0, 0.0, yaw), -yaw, 0.8, 0.0)   # the goal point stays down the hallway
        yaw += m.w * 0.15
        states.append(m.state)
        events += m.events
    assert states[0] == WAITING and all(m == WAITING for m in states[:13])
    assert LOOKING in states and states[-1] == BLOCKED
    assert [k for k, _ in events] == ["recovery", "blocked"]
    assert abs(math.degrees(yaw)) <= 30.0 + 10.0                           # the look stays about the hallway


def test_a_way_that_opens_ends_the_wait():
    lc = controller(wait_s=2.0)
    ys = np.arange(-1.5, 1.5, 0.05)
    across = np.stack([np.full_like(ys, 1.2), ys], 1)
    lc.observe(POSE, np.concatenate([walls(1.5), across]), fan())
    assert lc.follow(0.0, POSE, 0.0, 0.8, 0.0).state == WAITING
    lc.observe(POSE, walls(1.5), fan())                                     # the person walked on
    assert lc.follow(0.15, POSE, 0.0, 0.8, 0.0).state == TRACKING
    assert lc._no_path_since is not None                                    # ...the wait ends once it holds
    assert lc.follow(0.15 + 1.5, POSE, 0.0, 0.8, 0.0).state == TRACKING and lc._no_path_since is None


def test_a_robot_inside_inflated_space_still_finds_its_way_out():
    lc = controller()
    lc.observe(POSE, np.concatenate([walls(1.5), disc(0.0, 0.35, 0.05, 8)]), fan())   # a chair beside it
    m = lc.follow(0.0, POSE, 0.0, 0.8, 0.0)
    assert m.state in (TRACKING, ROTATING) and m.path is not None


def test_the_paper_heuristic_plans_too():
    lc = controller(heuristic="paper", alpha=0.5)
    lc.observe(POSE, np.concatenate([walls(2.0), disc(2.0, 0.0)]), fan())
    assert lc.follow(0.0, POSE, 0.0, 0.8, 0.8).state == TRACKING


@pytest.mark.parametrize("bad", [{"alpha": 1.5}, {"heuristic": "manhattan"}, {"goal_distance_m": 6.0},
                                 {"min_lookahead_m": 2.0}])
def test_planner_config_names_the_bad_value(bad):
    key = next(iter(bad))
    with pytest.raises(ValueError, match=key):
        PlannerConfig(**bad)


def test_an_arc_the_protective_stop_would_refuse_becomes_a_turn_toward_the_path():
    """A chair close ahead, a little left: the path goes right of it, but any forward arc from here
    sweeps it. The robot turns in place to the path's side (safety allows that) rather than asking
    for an arc the stop rule would refuse."""
    lc = controller()
    chair = disc(0.75, 0.2, 0.2)
    obstacles = np.concatenate([walls(2.0), chair])
    lc.observe(POSE, obstacles, fan())
    m = lc.follow(0.0, POSE, 0.0, 0.8, 0.0, obstacles=obstacles)
    assert m.state == ROTATING and m.v == 0.0 and m.w < 0.0
    free = lc.follow(0.0, POSE, 0.0, 0.8, 0.0, obstacles=walls(2.0))      # nothing close: it just drives
    assert free.state == TRACKING and free.v > 0.0


def test_a_turn_in_place_toward_the_path_keeps_its_way_until_it_tracks():
    """Turning left toward a path behind, the path flips to the right side (as one side of a table group and
    then the other come into view): it goes on turning left, not to and fro. Tracking again ends the turn."""
    lc = controller()
    lc.observe(POSE, walls(), fan(hfov_deg=359.0))
    first = lc.follow(0.0, POSE, math.radians(150), 0.8, 0.0)
    flipped = lc.follow(0.15, POSE, math.radians(-150), 0.8, 0.0)
    assert first.state == flipped.state == ROTATING and first.w > 0.0 and flipped.w > 0.0
    assert lc.follow(0.3, POSE, 0.0, 0.8, 0.0).state == TRACKING
    assert lc.follow(0.45, POSE, math.radians(-150), 0.8, 0.0).w < 0.0
