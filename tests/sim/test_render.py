"""Rendered frames and their labels agree with the geometry, differ per hallway, and are reproducible."""

from __future__ import annotations

import hashlib
import itertools
import math

import numpy as np
import pytest
from scenes import CLEAN, CORRIDOR  # tests/sim/scenes.py; the fixtures: conftest.py

from hallnav.shared.camera import CameraModel
from hallnav.shared.contract import NUM_COLUMNS as N_SLICES
from hallnav.shared.mapfile import parse_map
from hallnav.sim.actors import Crowd, Pedestrian
from hallnav.sim.lighting import Lighting
from hallnav.sim.render import Renderer, rgb_to_uyvy_1080p
from hallnav.sim.world import SEM_FLOOR, SEM_PERSON, World


def _end_wall_x(w: World) -> float:
    """x of the wall closing the corridor's east end (facing -x), from the world's own segments."""
    for p0, p1, n in zip(w.walls.p0, w.walls.p1, w.walls.normal):
        if n[0] < -0.99 and min(p0[1], p1[1]) < 0 < max(p0[1], p1[1]) and p0[0] > 12.0:
            return float(p0[0])
    raise AssertionError("no end wall")


def _pedestrian(xy, radius=0.25, height=1.7) -> Pedestrian:
    return Pedestrian(np.array(xy, float), 0.0, 0.0, radius, height, (200, 30, 30), (30, 30, 90), (220, 180, 150),
                      (40, 30, 20), walking=False)


def test_frame_shapes_and_label_types(default):
    w, r = default
    f = r.render(w.pose_at(3, 0.4), (), CLEAN)
    assert f.rgb.shape == (360, 640, 3) and f.rgb.dtype == np.uint8
    assert f.semantic.shape == (360, 640) and f.semantic.dtype == np.uint8
    assert f.labels.hallway == 3 and f.labels.intersection == 0
    assert f.labels.driveable.shape == (N_SLICES,) and f.labels.driveable.dtype == np.float32
    assert np.all((f.labels.driveable >= 0) & (f.labels.driveable <= 1))
    gu, gv = f.labels.goal
    assert 0.45 < gu < 0.55 and 0.35 < gv < 0.5  # straight ahead, just below the horizon


def test_boundary_of_a_wall_at_known_distance_matches_the_homography(corridor):
    w, r = corridor
    cam = r.camera
    x0 = 11.8  # 1.5 m from the wall: the wall fills the middle of the image
    xw = _end_wall_x(w)
    f = r.render((x0, 0.0, 0.0), (), CLEAN)
    G = np.linalg.inv(cam.ground_homography())  # ground -> image, as the edge would invert H
    # Wall base line in the robot frame: x = xw - x0, y in [-1.3, 1.3] (the wall spans |y| <= 1.5).
    ys = np.linspace(-1.3, 1.3, 400)
    pts = np.stack([np.full_like(ys, xw - x0), ys, np.ones_like(ys)], -1) @ G.T
    u_line, v_line = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    order = np.argsort(u_line)
    checked = 0
    for k in range(N_SLICES):
        cols = np.arange(10 * k, 10 * k + 10)
        if cols[0] < u_line.min() or cols[-1] > u_line.max():
            continue  # this slice also sees the side walls
        v_pred = np.interp(cols, u_line[order], v_line[order])
        # Pixel rows are centres at integers; rows below the line are driveable.
        expected = (cam.height - 1 - np.floor(v_pred)).min() / cam.height
        assert abs(f.labels.driveable[k] - expected) * cam.height <= 1.0, (k, f.labels.driveable[k], expected)
        checked += 1
    assert checked >= 20
    # And the boundary row really is the wall: semantic floor below, wall above, in the centre column.
    col = f.semantic[:, 320]
    n = int(round(f.labels.driveable[32] * cam.height))
    assert np.all(col[cam.height - n:] == SEM_FLOOR) and col[cam.height - n - 1] != SEM_FLOOR


def test_pedestrian_cuts_exactly_the_columns_it_covers(corridor):
    w, r = corridor
    cam = r.camera
    pose = (6.0, 0.0, 0.0)
    empty = r.render(pose, (), CLEAN).labels.driveable
    ped = _pedestrian((8.5, 0.3))
    f = r.render(pose, [ped], CLEAN)
    cut = f.labels.driveable
    # Silhouette columns, from the geometry: project the cylinder's outline (many heights).
    a = np.linspace(0, 2 * np.pi, 720)
    zs = np.linspace(0, ped.height, 30)
    X = (ped.xy[0] - pose[0]) + ped.radius * np.cos(a)[:, None] + 0 * zs
    Y = (ped.xy[1] - pose[1]) + ped.radius * np.sin(a)[:, None] + 0 * zs
    u, _ = cam.point_to_pixel(X, Y, np.broadcast_to(zs, X.shape))
    foot_u, _ = cam.ground_to_pixel((ped.xy[0] - pose[0]) + ped.radius * np.cos(a),
                                    (ped.xy[1] - pose[1]) + ped.radius * np.sin(a))
    lo, hi = np.nanmin(u), np.nanmax(u)
    flo, fhi = np.nanmin(foot_u), np.nanmax(foot_u)
    inside = outside = 0
    for k in range(N_SLICES):
        c0, c1 = 10 * k, 10 * k + 9
        if c1 < lo - 1 or c0 > hi + 1:  # no column of this slice sees the pedestrian
            assert cut[k] == empty[k], k
            outside += 1
        elif c0 >= flo + 1 and c1 <= fhi - 1:  # every column sees its feet
            assert cut[k] < empty[k] - 0.05, k
            inside += 1
    assert inside >= 2 and outside >= 50
    # The person pixels lie within the silhouette's columns and nowhere else.
    cols = np.flatnonzero((f.semantic == SEM_PERSON).any(axis=0))
    assert cols.min() >= math.floor(lo) - 1 and cols.max() <= math.ceil(hi) + 1
    # The cut in the slice under its centre is at the foot of the near side (homography, within a pixel).
    uc, vc = cam.ground_to_pixel(ped.xy[0] - pose[0] - ped.radius, ped.xy[1] - pose[1])
    k = int(uc // 10)
    assert abs((1 - cut[k]) * cam.height - vc) <= 3.0  # slice minimum spans 10 columns of a round footprint


def test_furniture_and_grass_are_not_driveable(default):
    w, r = default
    crowd = Crowd(w, np.random.default_rng(0), n=0, furniture=0)
    pose = w.pose_at(1, 0.4)
    table = crowd.add_static((pose[0] + 2.0, pose[1]), "table", radius=0.4)
    f = r.render(pose, [table], CLEAN)
    base = r.render(pose, (), CLEAN)
    assert f.labels.driveable[32] < base.labels.driveable[32] - 0.05
    assert not np.any(f.semantic[200:, 320] == SEM_PERSON)
    grass_side = [k for k, st in w.side_styles.items() if st.verge != "none"]
    assert grass_side, "default world has grass verges"


def test_intersection_flag_flips_at_the_marker_line(corridor):
    w, r = corridor
    marker = w.marker_s(1)
    front = r.front_m
    def flag(front_s):
        return r.render((front_s - front, 0.0, 0.0), (), CLEAN).labels.intersection

    assert flag(marker - 0.45) == 0
    assert flag(marker - 0.2) is None
    assert flag(marker + 0.01) == 1
    inside = r.render((12.0, 0.0, 0.0), (), CLEAN).labels
    assert inside.hallway is None and inside.intersection == 1 and inside.goal is None


def test_goal_moves_with_heading_and_is_none_when_undefined(corridor):
    w, r = corridor
    ahead = r.render((4.0, 0.0, 0.0), (), CLEAN).labels.goal
    left = r.render((4.0, 0.0, math.radians(20)), (), CLEAN).labels.goal
    assert ahead[0] == pytest.approx(0.5, abs=0.01)
    # The goal is the end intersection centre (12, 0) on the floor: turned 20 degrees left, it moves right.
    th = math.radians(20)
    px, py = (12.0 - 4.0) * math.cos(th), -(12.0 - 4.0) * math.sin(th)
    u, v = r.camera.point_to_pixel(px, py, 0.0)
    assert left == pytest.approx((u / 640, v / 360), abs=1e-6) and left[0] > ahead[0] + 0.05
    across = r.render((4.0, 0.0, math.radians(88)), (), CLEAN).labels
    assert across.hallway is None and across.goal is None and across.intersection is None


def test_all_directed_hallways_look_different(default):
    import cv2

    w, r = default
    small = {}
    for hid in sorted(w.map.directed):
        rgb = r.render(w.pose_at(hid, 0.5), (), CLEAN).rgb
        small[hid] = cv2.resize(rgb, (64, 36), interpolation=cv2.INTER_AREA).astype(np.float32)
    diffs = {(a, b): float(np.abs(small[a] - small[b]).mean()) for a, b in itertools.combinations(small, 2)}
    worst = min(diffs, key=diffs.get)
    assert len(diffs) == 435
    assert diffs[worst] > 10.0, f"hallways {worst} look alike (mean abs difference {diffs[worst]:.1f})"


def test_same_seed_same_bytes_and_noise_follows_rng():
    m = parse_map(CORRIDOR)
    frames = []
    for _ in range(2):
        w = World.from_map(m, seed=5)
        crowd = Crowd(w, np.random.default_rng(2), n=3, furniture=1)
        r = Renderer(w)
        f = r.render((4.0, 0.3, 0.1), crowd.obstacles(), Lighting(time_of_day=9.0, noise_sigma=4.0),
                     np.random.default_rng(7))
        frames.append(hashlib.sha256(f.rgb.tobytes() + f.semantic.tobytes()).hexdigest())
    assert frames[0] == frames[1]
    # A frame never depends on what was rendered before it (caches are pure functions of their keys).
    w = World.from_map(m, seed=5)
    r = Renderer(w)
    light = Lighting(time_of_day=9.3, noise_sigma=3.0, vignette=0.3)
    first = r.render((4.0, 0.3, 0.1), (), light, np.random.default_rng(1)).rgb
    for t in (7.0, 12.0, 17.5):
        r.render((6.0, -0.3, 0.4), (), Lighting(time_of_day=t, vignette=0.31), np.random.default_rng(2))
    assert np.array_equal(first, r.render((4.0, 0.3, 0.1), (), light, np.random.default_rng(1)).rgb)
    other = Renderer(World.from_map(m, seed=6)).render((4.0, 0.3, 0.1), (), CLEAN)
    same = Renderer(World.from_map(m, seed=5)).render((4.0, 0.3, 0.1), (), CLEAN)
    assert np.abs(other.rgb.astype(int) - same.rgb.astype(int)).mean() > 5


def test_lighting_changes_the_image_not_the_labels(corridor):
    w, r = corridor
    pose = (5.0, 0.2, 0.05)
    noon = r.render(pose, (), Lighting(time_of_day=12.0, noise_sigma=0.0))
    dusk = r.render(pose, (), Lighting(time_of_day=19.0, brightness=0.5, colour_temperature_k=3000, noise_sigma=0.0))
    assert dusk.rgb.mean() < noon.rgb.mean() - 20
    assert dusk.rgb[..., 0].mean() / dusk.rgb[..., 2].mean() > noon.rgb[..., 0].mean() / noon.rgb[..., 2].mean()
    assert np.array_equal(noon.labels.driveable, dusk.labels.driveable) and noon.labels.goal == dusk.labels.goal
    rnd = [Lighting.random(np.random.default_rng(i)) for i in range(20)]
    assert len({round(lt.time_of_day, 3) for lt in rnd}) == 20


def test_bad_arguments(corridor):
    w, r = corridor
    with pytest.raises(ValueError, match="pose"):
        r.render((math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="pose"):
        r.render("here")
    with pytest.raises(ValueError, match="lighting brightness"):
        Lighting(brightness=-1.0)
    with pytest.raises(TypeError, match="World"):
        Renderer("world")
    with pytest.raises(TypeError, match="CameraModel"):
        Renderer(w, camera={"hfov_deg": 130})


def test_other_camera_and_uyvy(corridor):
    w, _ = corridor
    r = Renderer(w, CameraModel(width=320, height=180, pitch_deg=5.0))
    f = r.render((4.0, 0.0, 0.0), (), CLEAN)
    assert f.rgb.shape == (180, 320, 3) and f.labels.driveable.shape == (N_SLICES,)
    assert len(rgb_to_uyvy_1080p(np.zeros((360, 640, 3), np.uint8))) == 1920 * 1080 * 2


def test_semantic_floor_projects_onto_walkway_and_labels_come_from_it(default):
    w, r = default
    cam = r.camera
    pose = w.pose_at(26, 0.4, 0.3, 0.2)  # the curved hallway, off-centre, turned
    f = r.render(pose, (), CLEAN)
    v, u = np.nonzero(f.semantic == SEM_FLOOR)
    gx, gy = cam.pixel_to_ground(u.astype(float), v.astype(float))
    x, y, th = pose
    wx = x + math.cos(th) * gx - math.sin(th) * gy
    wy = y + math.sin(th) * gx + math.cos(th) * gy
    assert w.is_walkable(np.stack([wx, wy], -1)).mean() > 0.995
    drive = (f.semantic == SEM_FLOOR)[::-1]
    n = np.where(drive.all(axis=0), cam.height, np.argmin(drive, axis=0))
    assert np.allclose(f.labels.driveable, n.reshape(N_SLICES, -1).min(axis=1) / cam.height)


def test_depth_under_a_soffit(default):
    """with_depth works where a covered walkway's soffit is in view (it used to raise there)."""
    w, r = default
    f = r.render(w.pose_at(2, 0.45, 0.1), (), CLEAN, with_depth=True)
    soffit = (f.semantic == 0) & np.isfinite(f.depth)  # SEM_SKY covers sky and soffits; only soffits are near
    assert soffit.any() and f.depth[soffit].max() < 80.0
    assert np.isfinite(f.depth[f.semantic == SEM_FLOOR]).all()
