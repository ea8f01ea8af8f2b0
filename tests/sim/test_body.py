"""The robot body: limits, collisions that are reported and never passed through; the Simulation wrapper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.shared.mapfile import parse_map
from hallnav.sim.actors import Pedestrian
from hallnav.sim.body import BodyConfig, OdometryError, RobotBody
from hallnav.sim.simulation import Simulation
from hallnav.sim.world import World

CORRIDOR = {"map": "corridor", "intersections": [{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [12.0, 0.0]}],
            "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0}]}


@pytest.fixture(scope="module")
def world():
    return World.from_map(parse_map(CORRIDOR), seed=0)


def _person(xy, radius=0.25):
    return Pedestrian(np.array(xy, float), 0.0, 0.0, radius, 1.7, (1, 2, 3), (1, 2, 3), (1, 2, 3), (1, 2, 3), False)


def test_speed_and_acceleration_limits(world):
    body = RobotBody(world, (3.0, 0.0, 0.0), BodyConfig(max_v=1.0, max_accel=0.5, max_w=1.0, max_alpha=2.0))
    body.step(5.0, 5.0, 0.1)
    assert body.v == pytest.approx(0.05) and body.w == pytest.approx(0.2)
    for _ in range(100):
        body.step(5.0, 0.0, 0.1)
    assert body.v == pytest.approx(1.0) and abs(body.w) < 1e-9


def test_odometry_and_exact_unicycle_motion(world):
    body = RobotBody(world, (3.0, 0.0, 0.0), BodyConfig(max_accel=100.0, max_alpha=100.0))
    body.step(0.5, 0.0, 2.0)
    assert body.pose[0] == pytest.approx(4.0) and body.odometry_m == pytest.approx(1.0)
    body.step(0.0, 1.0, math.pi / 2)  # turn in place a quarter circle
    assert body.pose[2] == pytest.approx(math.pi / 2) and body.pose[0] == pytest.approx(4.0)


def test_driving_into_the_end_wall_stops_and_reports(world):
    body = RobotBody(world, (10.0, 0.0, 0.0))
    hits = []
    for _ in range(200):
        r = body.step(1.2, 0.0, 0.1)
        if r.collision:
            hits.append(r.what)
            break
    assert hits == ["wall"] and body.collided and body.v == 0.0
    assert world.is_free(body.pose[:2], body.config.radius_m)  # stopped at contact, not inside
    assert body.pose[0] > 13.0  # ... and right at the wall (13.5 m), not before it
    r = body.step(1.2, 0.0, 0.1)  # pushing on changes nothing
    assert r.collision and body.pose[0] < 13.5 - body.config.radius_m + 0.01


def test_no_tunnelling_through_a_thin_obstacle_with_a_huge_step(world):
    body = RobotBody(world, (3.0, 0.0, 0.0), BodyConfig(max_accel=1e6))
    person = _person((4.5, 0.0), radius=0.05)
    r = body.step(1.2, 0.0, 5.0, [person])
    assert r.collision and r.what == "person"
    gap = math.hypot(body.pose[0] - 4.5, body.pose[1]) - (body.config.radius_m + 0.05)
    assert 0.0 <= gap < 0.005


def test_a_person_walking_into_a_standing_robot_is_a_collision(world):
    body = RobotBody(world, (3.0, 0.0, 0.0))
    r = body.step(0.0, 0.0, 0.1, [_person((3.4, 0.0))])
    assert r.collision and r.what == "person"


def test_grass_counts_as_an_obstacle():
    grassy = None
    for seed in range(20):  # find a seed whose corridor has a grass verge on the left
        w = World.from_map(parse_map(CORRIDOR), seed=seed)
        if w.side_styles[(0, 1)].verge != "none":
            grassy = w
            break
    assert grassy is not None
    body = RobotBody(grassy, (6.0, 0.0, math.pi / 2))
    for _ in range(50):
        r = body.step(1.0, 0.0, 0.1)
        if r.collision:
            break
    assert r.collision and r.what == "grass" and body.pose[1] < 1.5


def test_bad_arguments(world):
    with pytest.raises(ValueError, match="radius_m"):
        BodyConfig(radius_m=0.0)
    with pytest.raises(ValueError, match="not free"):
        RobotBody(world, (6.0, 5.0, 0.0))
    body = RobotBody(world, (3.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="v_cmd"):
        body.step(math.nan, 0.0, 0.1)
    with pytest.raises(ValueError, match="dt"):
        body.step(0.1, 0.0, -0.1)


def test_simulation_lockstep_and_reproducible():
    m = parse_map(CORRIDOR)

    def run():
        sim = Simulation(m, seed=4, pedestrians=3, start=(1, 0.2))
        poses = []
        for _ in range(20):
            sim.step(0.8, 0.05, 0.1)
            poses.append(sim.body.pose)
        return sim, poses, sim.camera_frame()

    a, pa, fa = run()
    b, pb, fb = run()
    assert pa == pb and np.array_equal(fa.rgb, fb.rgb)
    assert a.time == pytest.approx(2.0)
    assert a.ground_truth().hallway == 1 and fa.labels.hallway == 1
    with pytest.raises(ValueError, match="seed"):
        Simulation(m, seed=-2)
    with pytest.raises(ValueError, match="pedestrians"):
        Simulation(m, pedestrians=-1)
    with pytest.raises(Exception, match="start hallway 7"):
        Simulation(m, start=(7, 0.5))


def test_bench_command_runs_and_bad_map_is_one_line(tmp_path, capsys):
    from hallnav.cli import main

    assert main(["bench", "sim", "--frames", "3", "--pedestrians", "2", "--no-uyvy"]) == 0
    assert "frames/s" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("map: x\nintersections: []\nhallways: []\n")
    assert main(["bench", "sim", "--map", str(bad)]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.yaml" in err
    assert main(["bench", "sim", "--frames", "0"]) != 0
    assert "--frames" in capsys.readouterr().err


def test_odometry_error_drifts_like_a_small_base_and_repeats_by_seed(world):
    def drive(error):
        body = RobotBody(world, (1.0, 0.0, 0.0), BodyConfig(max_accel=100.0, max_alpha=100.0), error)
        for _ in range(90):
            body.step(1.0, 0.0, 0.1)
        return body

    exact = drive(None)
    assert exact.odometry_m == pytest.approx(exact.true_odometry_m) and exact.odometry_yaw == pytest.approx(0.0)
    runs = [drive(OdometryError(seed=s)) for s in range(40)]
    assert all(r.true_odometry_m == pytest.approx(exact.true_odometry_m) for r in runs)   # the truth is untouched
    errors = np.array([r.odometry_m - r.true_odometry_m for r in runs])
    yaw = np.degrees([r.odometry_yaw for r in runs])
    # 9 m: 1 % scale and 2 cm/sqrt(m) slip -> about 10 cm; 0.8 deg/sqrt(m) -> about 2.4 degrees
    assert 0.03 < errors.std() < 0.3 and 0.8 < yaw.std() < 6.0
    again = drive(OdometryError(seed=3))
    assert (again.odometry_m, again.odometry_yaw) == (runs[3].odometry_m, runs[3].odometry_yaw)
    with pytest.raises(ValueError, match="slip_sigma must be a number 0..0.5"):
        OdometryError(slip_sigma=-1.0)
