"""World geometry and pose labels: walkways, walls, is_free, locate() and the intersection marker."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from hallnav.shared.mapfile import load_map, parse_map
from hallnav.sim.world import INTERSECTION_BUFFER_M, World, WorldError

CORRIDOR = {"map": "corridor", "intersections": [{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [12.0, 0.0]}],
            "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0}]}


@pytest.fixture(scope="module")
def default_world():
    from hallnav.shared.mapfile import default_map_path

    return World.from_map(load_map(default_map_path()), seed=0)


@pytest.fixture(scope="module")
def corridor():
    return World.from_map(parse_map(CORRIDOR), seed=0)


def _digest(w: World) -> str:
    h = hashlib.sha256()
    for arr in (w.floor_rgb, w.floor_sem, w.atlas, w.walls.p0, w.walls.p1, w.ceiling_rgb):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def test_centrelines_are_walkable_and_walls_are_not(default_world):
    w = default_world
    for hid, d in w.map.directed.items():
        pts = np.array([d.point_at(s) for s in np.linspace(0, d.length, 40)])
        assert w.is_walkable(pts).all(), f"hallway {hid} centreline not walkable"
        # Just beyond the walkway edge there is grass or wall, never walkway (away from intersections).
        s = d.length / 2
        h = d.heading_at(s)
        n = np.array([-math.sin(h), math.cos(h)])
        for side in (1, -1):
            p = d.point_at(s) + side * n * (d.width / 2 + 0.1)
            assert not w.is_walkable(p), f"hallway {hid}: walkway continues beyond its width"
    assert len(w.walls) > 20
    # Every wall segment borders open ground on its normal side and solid ground on the other.
    mids = (w.walls.p0 + w.walls.p1) / 2
    open_side = w._lookup(w.walkable | w.grass, mids + w.walls.normal * 0.1)
    solid_side = w._lookup(w.walkable | w.grass, mids - w.walls.normal * 0.1)
    assert open_side.mean() > 0.95 and solid_side.mean() < 0.05


def test_materials_include_brick_concrete_glass_hedge_and_grass(default_world):
    w = default_world
    materials = {st.wall.material for st in w.side_styles.values()}
    materials |= {st.material for st in w.intersection_styles.values()}
    assert {"brick", "concrete", "glass", "hedge"} <= materials
    assert w.grass.any() and len(w.rails) > 0
    assert any(w.covered.values())  # some walkways have a soffit instead of sky


def test_same_seed_same_world_different_seed_different(corridor):
    again = World.from_map(parse_map(CORRIDOR), seed=0)
    assert _digest(again) == _digest(corridor)
    other = World.from_map(parse_map(CORRIDOR), seed=1)
    assert _digest(other) != _digest(corridor)


def test_is_free(corridor):
    w = corridor
    assert w.is_free((6.0, 0.0), 0.3)
    assert w.is_free((6.0, 1.15), 0.3)  # 5 cm from the edge
    assert not w.is_free((6.0, 1.3), 0.3)  # disc pokes beyond the walkway
    assert not w.is_free((6.0, 0.0), 1.6)  # wider than the hallway
    assert not w.is_free((6.0, 5.0), 0.1)  # inside the solid block
    assert not w.is_free((500.0, 0.0), 0.1)  # off the raster
    with pytest.raises(ValueError, match="radius"):
        w.is_free((6.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="xy"):
        w.is_free((math.nan, 0.0), 0.3)


def test_locate_hallway_direction_and_undefined_cases(default_world):
    w = default_world
    for hid, d in w.map.directed.items():
        info = w.locate(w.pose_at(hid, 0.5))
        assert info.hallway == hid and info.heading_error == pytest.approx(0.0, abs=1e-9)
        assert info.s == pytest.approx(d.length / 2, abs=1e-6)
        turned = w.locate(w.pose_at(hid, 0.5, heading_offset=math.radians(60)))
        assert turned.hallway == hid
        across = w.locate(w.pose_at(hid, 0.5, heading_offset=math.radians(89)))
        assert across.hallway is None and across.intersection is None
        back = w.locate(w.pose_at(hid, 0.5, heading_offset=math.pi))
        assert back.hallway == d.reverse_id
    inter = w.map.intersections[5].xy
    info = w.locate((inter[0] + 0.3, inter[1] - 0.2, 0.7))
    assert info.in_intersection and info.hallway is None and info.intersection == 1 and info.intersection_id == 5
    far = w.locate((9.0, 7.0, 0.0))  # inside a building block
    assert far.hallway is None and far.intersection is None and not far.in_intersection


def test_a_hallway_that_goes_on_straight_past_its_end_does_not_claim_the_next_one():
    """Two hallways nearly in one line through an intersection: every pose in one is that one's, however near
    the other's line it lies (the offset from a hallway's line is not a distance from the hallway)."""
    ends = [(45.2, 0.7), (45.7, 15.4), (46.4, 30.0)]        # lengths that are not round numbers
    straight = {"map": "straight", "intersections": [{"id": i + 1, "xy": list(xy)} for i, xy in enumerate(ends)],
                "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0},
                             {"ids": [3, 4], "from": 2, "to": 3, "width": 3.0}]}
    w = World.from_map(parse_map(straight), seed=0)
    for (a, b), first in (((ends[1], ends[2]), 3), ((ends[1], ends[0]), 2)):
        (ax, ay), (bx, by) = a, b
        heading = math.atan2(by - ay, bx - ax)
        n = (-math.sin(heading), math.cos(heading))
        for f in np.linspace(0.2, 0.8, 7):             # the middle of the hallway, clear of both squares
            for lateral in (-0.6, -0.1, 0.0, 0.1, 0.6):
                pose = (ax + f * (bx - ax) + lateral * n[0], ay + f * (by - ay) + lateral * n[1], heading)
                assert w.locate(pose).hallway == first, (first, f, lateral)


def test_intersection_flag_flips_at_the_marker(corridor):
    w = corridor
    d = w.map.directed[1]
    marker = d.length - w.map.intersection_radius(2)
    assert w.marker_s(1) == pytest.approx(marker)
    front = 0.3
    def flag(front_s):
        return w.locate((front_s - front, 0.2, 0.0), front_m=front).intersection

    assert flag(marker - INTERSECTION_BUFFER_M - 0.01) == 0
    assert flag(marker - INTERSECTION_BUFFER_M + 0.01) is None
    assert flag(marker - 0.01) is None
    assert flag(marker + 0.001) == 1
    assert flag(marker + 0.5) == 1
    assert flag(2.0) == 0
    # Reverse direction: the marker is at the other end.
    back = w.locate((w.map.intersection_radius(1) + 0.3 - 0.001, 0.0, math.pi), front_m=0.3)
    assert back.hallway == 2 and back.intersection == 1


def test_bad_arguments_are_one_line_errors(corridor):
    with pytest.raises(WorldError, match="needs a hallnav.shared.mapfile.Map"):
        World.from_map({"map": "x"})
    with pytest.raises(WorldError, match="seed"):
        World.from_map(parse_map(CORRIDOR), seed=-1)
    with pytest.raises(WorldError, match="unknown hallway 9"):
        corridor.pose_at(9, 0.5)
    with pytest.raises(WorldError, match="fraction"):
        corridor.pose_at(1, 1.5)
    with pytest.raises(ValueError, match="pose"):
        corridor.locate((0.0, math.inf, 0.0))
    huge = dict(CORRIDOR, intersections=[{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [900.0, 0.0]}])
    with pytest.raises(WorldError, match="too large"):
        World.from_map(parse_map(huge))


def test_curved_map_from_file(small_map_path):
    w = World.from_map(load_map(small_map_path), seed=3)
    d = w.map.directed[5]  # the curved one
    for frac in (0.25, 0.5, 0.75):
        assert w.locate(w.pose_at(5, frac)).hallway == 5
        assert w.is_free(w.pose_at(5, frac)[:2], 0.3)
    assert d.length > 12.0


def test_world_does_not_depend_on_opencv_thread_count():
    import cv2

    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        one = World.from_map(parse_map(CORRIDOR), seed=2)
        cv2.setNumThreads(max(2, threads))
        many = World.from_map(parse_map(CORRIDOR), seed=2)
    finally:
        cv2.setNumThreads(threads)
    assert _digest(one) == _digest(many) and np.array_equal(one.dist_m, many.dist_m)
    assert cv2.getNumThreads() == threads
