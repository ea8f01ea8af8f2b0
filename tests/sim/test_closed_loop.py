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
    1.2 m free, which the network smooths narrower: the planner has to find the gap and take it."""
    from hallnav.shared.route import plan_route

    cfg = C.load_edge_config(REPO / "deploy" / "config" / "edge.yaml",
                             {"perception": {"model": str(shipped_onnx), "threads": 1}})
    plan = plan_route(default_map, 1, "library")
    spec = RouteSpec(1, 0.15, plan.dest, plan.stop_at, list(plan.steps), seed=0)
    result = run_route(cfg, default_map, spec, pedestrians=4, furniture=6, block=False, idle_frames=150,
                       max_sim_s=120.0)
    assert_passed(result)


def _oracle_loop(default_map, start=(1, 0.3), **cfg_over):
    from hallnav.edge.build import make_parts
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.sim.simulation import make_sim

    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}, **cfg_over})
    sim = make_sim(cfg, default_map, start=start, seed=0, pedestrians=0, furniture=0)
    parts = make_parts(cfg, default_map, sim=sim)
    outbox = ListOutbox()
    return cfg, sim, EdgeLoop(cfg, default_map, parts.camera, parts.source, parts.drive, outbox, lockstep=True), outbox


def test_an_intrusion_is_a_walker_ahead_of_the_front_not_one_overtaking_alongside():
    """The judge opens an episode for a pedestrian in the corridor ahead of the body's front, and ends it once
    the robot has passed them; one who comes up beside it from behind (out of the camera's view) counts only
    once it is ahead of the front."""
    from types import SimpleNamespace

    import numpy as np

    from hallnav.sim.actors import random_pedestrian
    from hallnav.sim.evaluate import _track_intrusions

    rng = np.random.default_rng(0)
    beside = random_pedestrian(rng, (0.2, -0.57), 0.0)
    ahead = random_pedestrian(rng, (1.5, 0.1), 3.14)
    away = random_pedestrian(rng, (1.5, 2.0), 0.0)
    sim = SimpleNamespace(body=SimpleNamespace(pose=(0.0, 0.0, 0.0)),
                          crowd=SimpleNamespace(pedestrians=[beside, ahead, away]))
    episodes: dict = {}
    done: list = []
    _track_intrusions(sim, 0.3, 0.45, 0.8, episodes, done)
    assert set(episodes) == {id(ahead)} and not done
    beside.xy = np.array([0.9, -0.3])   # it walks on, into the path ahead
    _track_intrusions(sim, 0.3, 0.45, 0.8, episodes, done)
    assert set(episodes) == {id(ahead), id(beside)}
    assert episodes[id(beside)]["min_gap"] < 0.5 and not episodes[id(beside)]["stopped"]
    ahead.xy = np.array([-0.5, 0.6])   # passed: behind the robot now, the episode is over (and was handled)
    _track_intrusions(sim, 0.3, 0.45, 0.8, episodes, done)
    assert set(episodes) == {id(beside)} and [(i.pedestrian, i.handled) for i in done] == [(id(ahead), True)]


def test_the_scenario_blocks_only_hallways_that_leave_a_way_round(tmp_path):
    """``--blocked-share``: a blocked hallway is one of the route's inner ones with a way round it from where the
    robot turns back; a route whose inner hallways have none is not blocked (it could only be reported)."""
    import numpy as np

    from hallnav.shared.mapgen import generate_yaml
    from hallnav.sim.evaluate import _way_round, block_some, random_route

    path = tmp_path / "campus.yaml"
    path.write_text(generate_yaml(8202))
    campus = load_map(path)
    rng = np.random.default_rng(8202)
    specs = [random_route(campus, rng, 4, 2) for _ in range(20)]
    block_some(campus, specs, 8202, 1.0)
    kinds = set()
    for spec in specs:
        inner = [st.hallway for st in spec.steps[1:-1]]
        if spec.blocked is not None:
            assert spec.blocked in inner and _way_round(campus, spec, spec.blocked)
            kinds.add("blocked")
        elif inner:
            assert not any(_way_round(campus, spec, h) for h in inner)
            kinds.add("none with a way round")
    assert kinds == {"blocked", "none with a way round"}   # this campus has both kinds of route


def test_a_hallway_blocked_wall_to_wall_is_reported_not_waited_out(default_map):
    """Tables across the whole width: no path, a wait, a look either side, then one ``blocked`` event."""
    import math

    from hallnav.shared.messages import Command

    cfg, sim, loop, outbox = _oracle_loop(default_map, planner={"blocked_report_s": 12.0})
    d = default_map.directed[1]
    s = 0.3 * d.length + 3.0
    h = d.heading_at(s)
    normal = (-math.sin(h), math.cos(h))
    for lat in [k * 0.5 - d.width / 2 + 0.25 for k in range(int(d.width / 0.5) + 1)]:
        p = d.point_at(s)
        sim.crowd.add_static((p[0] + lat * normal[0], p[1] + lat * normal[1]), "table", radius=0.3)
    loop.submit_command(Command(robot=cfg.robot, kind="route", id="r", mission="m", map=default_map.hash,
                                steps=tuple(route_steps(default_map, 1, 17, None))))
    kinds = []
    while loop.sim_time < 40.0 and "blocked" not in kinds:
        kinds += [k for k, _ in loop.step().events]
    assert "blocked" in kinds and "collision" not in kinds, kinds
    assert kinds.index("recovery") < kinds.index("blocked")
    blocked = next(e for e in outbox.events if e.kind == "blocked")
    assert blocked.hallway == 1 and blocked.mission == "m" and "no path" in blocked.detail
    assert loop.mode == "stopped" and loop.sim_time < 12.0 + 10.0


def test_every_command_passes_safety_then_the_limiter_last(default_map):
    """Whatever makes the command -- the path tracker, a recovery look, an intersection turn, teleop --
    the e-stop latch zeroes what reaches the drive: safety is the last gate, the limiter after it."""
    from hallnav.shared.messages import Command

    cfg, sim, loop, _ = _oracle_loop(default_map)
    sent = []
    send = loop.drive.send
    loop.drive.send = lambda v, w, dt: sent.append((v, w)) or send(v, w, dt)
    loop.submit_command(Command(robot=cfg.robot, kind="route", id="r", mission="m", map=default_map.hash,
                                steps=tuple(route_steps(default_map, 1, 17, None))))
    for _ in range(30):
        loop.step()
    assert max(v for v, _ in sent) > 0.3                        # it was driving
    makers = {"follow": lambda: None,
              "look": lambda: setattr(loop.local, "_no_path_since", loop.sim_time - cfg.planner.wait_s - 1),
              "turn": lambda: setattr(loop.executor, "phase", "turn"),
              "teleop": lambda: loop.safety.teleop.update(0.5, 0.8, True, loop.now())}
    for name, make in makers.items():
        loop.safety.estop.trigger("test")
        make()
        sent.clear()
        for _ in range(3):
            loop.step()
        assert sent and all(v == 0.0 and w == 0.0 for v, w in sent), (name, sent)
        loop.safety.estop.reset()
        loop.safety.teleop.clear()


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
    assert "units:" in d["machine"] and "GFLOP/s" in d["machine"]   # the CPU's units and matmul ceiling


def test_drifting_odometry_is_fused_with_wifi_and_the_markers(default_map):
    """With a base's odometry error, the executor's position along the hallway is the fused one."""
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"}, "sim": {"odometry_drift": 2.0}})
    spec = spec_for(default_map, 1, 0.25, 17, 0.5, seed=3)
    result = run_route(cfg, default_map, spec, pedestrians=0, block=False,
                       wifi_model=str(REPO / "models" / "wifi.npz"))
    assert_passed(result)
    sums = result.along_sq
    assert {"fused", "odometry", "wifi", "paper_b"} <= set(sums)
    assert sums["wifi"][1] >= 3 and sums["fused"][1] > 30   # WiFi fixes every 2 s along hallway 17
    rms = {k: (v[0] / v[1]) ** 0.5 for k, v in sums.items()}
    assert rms["fused"] < 1.0 and rms["wifi"] < 4.0
    assert abs(result.stop_error_m) < 1.0
