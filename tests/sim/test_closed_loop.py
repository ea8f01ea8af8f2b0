"""Closed loop in the simulator: the edge loop drives routes of the default map, lockstep, in-process.

CI runs a few short routes: one with the simulator's ground truth (sim_oracle,
to test control and safety apart from the network) and, when the shipped
model is there, two with the network. The full acceptance run (20 routes,
network) is ``pytest -m slow`` or ``hallnav edge eval-routes --n 20 --seed 1``.
"""

from __future__ import annotations

import os

import pytest

from hallnav.edge import config as C
from hallnav.shared.mapfile import load_map
from hallnav.shared.messages import RouteStep
from hallnav.sim.evaluate import RouteSpec, eval_routes, route_steps, run_route
from tests.conftest import REPO

# Lockstep runs are compute-bound: about 60-110 s each on a quiet 2-core machine, up to 2.5x that with
# another CPU-heavy job beside them. The limit leaves room for that (the suite's default is 300 s).
LOADED_MACHINE_S = 900

needs_model = pytest.mark.skipif(not (REPO / "models" / "default.pt").is_file(),
                                 reason="models/default.pt (the shipped network) not there yet")


@pytest.fixture(scope="module")
def shipped_onnx():
    """The exported shipped network the edge runs (models/default.onnx, made from the .pt when missing)."""
    from hallnav.deploy.demo import robot_model

    return robot_model(None)


@pytest.fixture(scope="module")
def default_map():
    return load_map(REPO / "deploy" / "maps" / "default.yaml")


def spec_for(m, start: int, fraction: float, dest: int, stop_at: float | None, seed: int) -> RouteSpec:
    return RouteSpec(start, fraction, dest, stop_at, route_steps(m, start, dest, stop_at), seed)


def assert_passed(result):
    assert not result.collisions, result.collisions
    assert result.arrived, result.failure or result.events[-5:]
    assert result.correct_hallway, f"ended in hallway {result.final_hallway}: {result.events[-5:]}"
    assert all(x.handled for x in result.intrusions), result.intrusions


def test_oracle_route_with_a_turn_and_a_pedestrian_in_the_way(default_map):
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    # 1 runs east from intersection 1 to 2, then left into 17 (north), stopping half-way along it
    spec = spec_for(default_map, 1, 0.25, 17, 0.5, seed=3)
    assert [s.hallway for s in spec.steps] == [1, 17] and spec.steps[0].turn == "left"
    result = run_route(cfg, default_map, spec, pedestrians=2)
    assert_passed(result)
    assert result.intrusions, "the pedestrian placed in the path was never in the path"
    assert abs(result.stop_error_m) < 1.0
    kinds = [e.split(":")[0] for e in result.events]
    for kind in ("mission_started", "intersection", "turn_start", "turn_done", "arrived"):
        assert kind in kinds


def test_oracle_u_turn_and_end_of_hallway_stop(default_map):
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    # 29 runs east to the dead end 11: a U-turn there into 30, which ends at intersection 10
    spec = RouteSpec(29, 0.3, 30, None, [RouteStep(29, "back"), RouteStep(30, "none")], seed=4)
    result = run_route(cfg, default_map, spec, pedestrians=1, block=False)
    assert_passed(result)


def test_off_route_is_replanned_as_the_mission_service_does(default_map):
    """The route says the robot is in 3; it is in 1. The edge reports off_route, the route is
    planned again from 1 (left into 17) and it arrives; without that it would U-turn at 2."""
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    wrong = route_steps(default_map, 3, 17, 0.5)
    assert [s.hallway for s in wrong] == [3, 4, 17]
    spec = RouteSpec(1, 0.25, 17, 0.5, wrong, seed=5)
    result = run_route(cfg, default_map, spec, pedestrians=0, furniture=0, block=False)
    assert result.replans == 1, result.events
    assert any(e.startswith("off_route: localised in hallway 1") for e in result.events), result.events
    assert_passed(result)


def test_only_reruns_the_numbered_routes_of_the_sample(default_map):
    """--only 20 drives the 20th route of the seed's sample (as the report numbers it), not another."""
    import numpy as np

    from hallnav.sim.evaluate import check_route_numbers, random_route

    rng = np.random.default_rng(1)
    sample = [random_route(default_map, rng) for _ in range(20)]
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    summary = eval_routes(cfg, default_map, n=20, seed=1, only=[20], progress=False, pedestrians=0)
    assert [r.spec for r in summary.results] == [sample[19].describe()]
    assert summary.routes == 1 and summary.passed == 1, summary.line()
    with pytest.raises(ValueError, match="0,21"):
        check_route_numbers([0, 3, 21], 20)


@needs_model
@pytest.mark.timeout(LOADED_MACHINE_S)
def test_network_localises_detects_and_turns_closed_loop(default_map, shipped_onnx):
    """The network drives (localisation, intersection, goal point, driveable) a route with a turn.

    An empty building (no pedestrians, no furniture): obstacle handling with
    the network is what the acceptance run below measures.
    """
    cfg = C.load_edge_config(None, {"perception": {"type": "network", "model": str(shipped_onnx), "threads": 1}})
    spec = spec_for(default_map, 1, 0.3, 17, 0.5, seed=11)
    result = run_route(cfg, default_map, spec, pedestrians=0, furniture=0, block=False)
    assert_passed(result)
    assert any(e.startswith("turn_done") for e in result.events)
    assert abs(result.stop_error_m) < 1.5
    # straight through intersection 4, right at 7, stop at the end of 9 (intersection 8)
    spec = spec_for(default_map, 13, 0.3, 9, None, seed=12)
    assert [s.hallway for s in spec.steps] == [13, 15, 9]
    assert_passed(run_route(cfg, default_map, spec, pedestrians=0, furniture=0, block=False))


@needs_model
@pytest.mark.timeout(LOADED_MACHINE_S)
def test_network_gets_round_a_chair_in_the_middle_of_the_hallway_as_in_the_demo(default_map, shipped_onnx):
    """The demo's first leg (hallway 1 to the library, its world: seed 0, 4 pedestrians, 6 furniture
    groups), the goto after 150 idle frames. A chair on the middle side of the table at x = 14 m leaves
    1.2 m free; the network smooths that gap shut, so the robot stops before it and sweeps. With the sweep
    at 50 deg and headings within 60 deg of the goal it stood there until the timeout (measured); it
    has to look 60-70 deg round to see and take the gap."""
    from hallnav.shared.route import plan_route

    cfg = C.load_edge_config(REPO / "deploy" / "config" / "edge.yaml",
                             {"perception": {"model": str(shipped_onnx), "threads": 1}})
    plan = plan_route(default_map, 1, "library")
    spec = RouteSpec(1, 0.15, plan.dest, plan.stop_at, list(plan.steps), seed=0)
    result = run_route(cfg, default_map, spec, pedestrians=4, furniture=6, block=False, idle_frames=150,
                       max_sim_s=120.0)
    assert_passed(result)


def test_a_creep_of_a_few_centimetres_neither_restarts_the_wait_nor_the_sweep(default_map):
    """Before a chair the network may show a false opening for a frame: the planner creeps a few
    centimetres and stops again. Measured with a better-trained network in the demo's world: every creep
    restarted the 6 s wait and the sweep from scratch, so it never reached the real gap 60-70 deg round.
    Only blocked_progress_m of driving ends the wait. Real loop, real sim body; the calls are the loop's."""
    from hallnav.edge.build import make_parts
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.sim.simulation import make_sim

    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    sim = make_sim(cfg, default_map, start=(1, 0.3), seed=0, pedestrians=0, furniture=0)
    parts = make_parts(cfg, default_map, sim=sim)
    loop = EdgeLoop(cfg, default_map, parts.camera, parts.source, parts.drive, ListOutbox(), lockstep=True)
    loop.step()
    p, dt = loop.last, 0.1
    t = 0.0
    while t < cfg.control.blocked_recover_s + dt:            # stopped before the chair
        v, w, reason = loop._unstick(t, 0.0, 0.0, "", p)
        t += dt
    assert v == 0.0 and w != 0.0 and "looking for a way around" in reason
    sign = loop._recover_sign
    for _ in range(3):                                         # a false opening: creep 0.1 m/s, really
        assert loop._unstick(t, 0.1, 0.0, "", p)[0] == 0.1
        parts.drive.send(0.1, 0.0, dt)
        t += dt
    assert 0.0 < parts.drive.odometry_m < cfg.control.blocked_progress_m
    v, w, reason = loop._unstick(t, 0.0, 0.0, "", p)           # stopped again: the sweep goes on
    assert v == 0.0 and w * sign > 0.0 and "looking for a way around" in reason
    while parts.drive.odometry_m <= cfg.control.blocked_progress_m:   # a real way forward ends it
        loop._unstick(t, 0.3, 0.0, "", p)
        parts.drive.send(0.3, 0.0, dt)
        t += dt
    assert loop._unstick(t, 0.3, 0.0, "", p) == (0.3, 0.0, "")
    assert loop._unstick(t + dt, 0.0, 0.0, "", p) == (0.0, 0.0, "")   # a new wait begins


def test_after_a_sweep_finds_a_way_the_robot_steers_for_the_hallway_not_the_goal_point(default_map):
    """Measured with a better-trained network on the demo's first leg: the sweep found the way past a
    chair 57 deg off the hallway, where the camera sees mostly wall; the goal point predicted there led the
    robot round to -150 deg, it localised in the hallway it came from and replanned back to the start.
    For recover_hold_m after a sweep the planner steers for the hallway's heading where the robot stopped;
    then the goal point again. Real loop, real sim body (oracle perception); the calls are the loop's."""
    import math

    from hallnav.edge.build import make_parts
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.shared.messages import Command
    from hallnav.sim.simulation import make_sim

    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    sim = make_sim(cfg, default_map, start=(1, 0.3), seed=0, pedestrians=0, furniture=0)
    parts = make_parts(cfg, default_map, sim=sim)
    loop = EdgeLoop(cfg, default_map, parts.camera, parts.source, parts.drive, ListOutbox(), lockstep=True)
    loop.submit_command(Command(robot=cfg.robot, kind="route", id="r", mission="m", map=default_map.hash,
                                steps=tuple(route_steps(default_map, 1, 3, None))))
    loop.step()
    bearings = []
    plan = loop.planner.plan
    loop.planner.plan = lambda bearing, *a, **k: bearings.append(bearing) or plan(bearing, *a, **k)
    p, dt, t = loop.last, 0.1, 0.0
    while t < cfg.control.blocked_recover_s + dt:              # blocked: the wait, then the sweep starts
        v, w, reason = loop._unstick(t, 0.0, 0.0, "", p)
        t += dt
    assert "looking for a way around" in reason and not loop._passing()
    for _ in range(10):                                        # the sweep turns ~0.5 rad
        parts.drive.send(0.0, w, dt)
    stopped_facing = loop._recover_from = loop._recover_from + 0.3   # the goal pointed 0.3 rad off there
    loop._unstick(t, 0.3, 0.0, "", p)                           # a way: the planner drives

    def drive_holding(until_m):
        while parts.drive.odometry_m < until_m:
            bearings.clear()
            yaw = parts.drive.yaw_rad                            # the heading this step plans from
            loop.step()
            assert bearings == [pytest.approx(math.remainder(stopped_facing - yaw, 2 * math.pi), abs=1e-9)]
            assert abs(loop.last.goal_bearing - bearings[0]) > 0.05   # not the goal point's

    drive_holding(1.0)
    p = loop.last                                              # blocked again within the hold: the new
    t0 = t = loop.sim_time                                     # sweep turns about the held heading
    while t < t0 + cfg.control.blocked_recover_s + dt:
        loop._unstick(t, 0.0, 0.0, "", p)
        t += dt
    assert loop._recover_sign and loop._recover_from == stopped_facing and not loop._passing()
    start = parts.drive.odometry_m
    loop.step()                                                # a way again: a new hold
    drive_holding(start + cfg.control.recover_hold_m - 0.2)
    while parts.drive.odometry_m < start + cfg.control.recover_hold_m + 0.1:
        loop.step()
    bearings.clear()
    loop.step()
    assert not loop._passing() and bearings == [pytest.approx(loop.last.goal_bearing, abs=1e-9)]


@pytest.mark.slow
@needs_model
def test_acceptance_twenty_random_routes_with_the_network(default_map, shipped_onnx):
    """The acceptance run: at least 19 of 20 arrive in the right hallway, no collisions, every intrusion handled."""
    cfg = C.load_edge_config(None, {"perception": {"type": "network", "model": str(shipped_onnx), "threads": 1}})
    workers = max(1, min(8, (os.cpu_count() or 2)))
    summary = eval_routes(cfg, default_map, n=20, seed=1, workers=workers, progress=False)
    assert summary.arrived_right_hallway >= 19, summary.line()
    assert summary.collisions == 0, summary.line()
    assert summary.intrusions_handled == summary.intrusions, summary.line()


def test_bench_runs_over_real_zenoh(default_map):
    from hallnav.sim.edge_bench import run_bench

    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}})
    report = run_bench(cfg, default_map, frames=15, warmup=3)
    d = report.data
    assert d["latency"]["n"] >= 10 and d["latency"]["p50_ms"] > 0
    for stage in ("capture", "inference", "filters", "control", "publish"):
        assert d["stages"][stage]["n"] == 15
    assert 0 < d["uyvy_p50_ms"] < 50
    assert "capture -> subscriber" in report.text()
