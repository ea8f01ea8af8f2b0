"""Closed-loop evaluation: the edge loop drives the simulator along random routes.

    hallnav edge eval-routes --n 20 --seed 1                 # the shipped network
    hallnav edge eval-routes --n 3 --perception sim_oracle   # control/safety only (dev tool)

Each route: a random start (hallway, fraction), a random destination hallway
(half of them with a ``stop_at`` fraction), planned with the offboard
planner, executed by the same ``EdgeLoop`` the node runs -- in-process and in
lockstep (no Zenoh needed), so a run is deterministic for a seed. Pedestrians
walk the map, and one more is placed standing in the robot's path in every
route's first long hallway.

When the edge reports ``off_route``, the route is replanned from the hallway
the robot has localised itself in and sent again, as the mission service does
(hallnav.offboard.service; DESIGN.md: "replan when the filtered localisation
is confidently off the route"), so a wrong branch taken at a junction is
recovered the way the whole system recovers it.

Positioning: on every frame the robot follows a hallway after its first turn,
the executor's fused distance along it and the raw odometry's since the turn
are compared with the simulator's truth (the robot's centre); each route
reports both errors' RMS, and a ``stop_at`` route its stop error. With
``sim.odometry_drift`` > 0 (``--odometry-drift``) the body's odometry drifts.

A route passes when the robot reports ``arrived`` with the simulator's ground
truth in the destination hallway (or, for an end-of-hallway stop, in that
hallway's end intersection) and nothing was hit. Every "intrusion" -- a
pedestrian inside the robot's corridor less than 3 m ahead of its front -- is
checked: handled if the robot stopped, or passed keeping >= 0.1 m of gap. An
episode ends when the pedestrian is over 3 m away or behind the robot. One who
comes up beside the body from behind, out of the camera's view, opens one only
once ahead of the front. (A contact is a collision, whoever walked into whom.)
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from hallnav.edge import config as C
from hallnav.edge.build import make_parts
from hallnav.edge.loop import EdgeLoop, ListOutbox
from hallnav.shared.mapfile import Map
from hallnav.shared.messages import RouteStep
from hallnav.sim.simulation import make_sim

INTRUSION_AHEAD_M = 3.0


@dataclass
class RouteSpec:
    start: int
    start_fraction: float
    dest: int
    stop_at: float | None
    steps: list[RouteStep]
    seed: int
    blocked: int | None = None  # a hallway of the route the scenario blocks wall to wall (half-way along)

    def describe(self) -> str:
        at = "end" if self.stop_at is None else f"{self.stop_at:.2f}"
        block = "" if self.blocked is None else f", hallway {self.blocked} blocked"
        via = [s.hallway for s in self.steps]
        return f"{self.start}@{self.start_fraction:.2f} -> {self.dest}@{at} via {via}{block}"


@dataclass
class Intrusion:
    pedestrian: int
    min_gap_m: float
    stopped: bool
    handled: bool


@dataclass
class RouteResult:
    spec: str
    arrived: bool
    correct_hallway: bool
    final_hallway: int | None
    collisions: list[str]
    intrusions: list[Intrusion]
    sim_seconds: float
    frames: int
    wall_seconds: float
    stop_error_m: float | None = None
    replans: int = 0
    events: list[str] = field(default_factory=list)
    failure: str = ""
    blocked: list[int] = field(default_factory=list)  # hallways the edge reported blocked

    scenario_blocked: int | None = None
    # per source (fused, odometry, wifi, scene, paper_b): [sum of squared along-hallway errors, samples]
    along_sq: dict[str, list[float]] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.arrived and self.correct_hallway and not self.collisions

    @property
    def reported_blocked(self) -> bool:
        """The scenario's blocked hallway was reported, and the robot went round it or was told no way is left."""
        if self.scenario_blocked is None or self.collisions:
            return False
        return self.scenario_blocked in self.blocked and (self.passed or self.failure.startswith("blocked:"))


def route_steps(map_: Map, start: int, dest: int, stop_at: float | None, closed=()) -> list[RouteStep]:
    """The mission service's plan from hallway ``start`` to hallway ``dest``, stopping at ``stop_at``."""
    from hallnav.shared.route import plan_route

    plan = plan_route(map_, start, str(dest), closed)
    return list(plan.steps[:-1]) + [RouteStep(dest, "none", stop_at)]


def block_some(map_: Map, specs: list[RouteSpec], seed: int, share: float) -> None:
    """In ``share`` of the routes, one hallway of the route (not where it starts or stops) is to be blocked
    wall to wall: one that leaves a way round from where the robot turns back in it (a hallway with none can
    only be reported) -- the drawn one, else the next of the route that has one. Drawn apart from the
    routes: the same seed gives the same routes."""
    draw = np.random.default_rng([seed, 0xB10C])
    for spec in specs:
        inner = [st.hallway for st in spec.steps[1:-1]]
        if inner and draw.random() < share:
            k = int(draw.integers(len(inner)))
            spec.blocked = next((inner[(k + i) % len(inner)] for i in range(len(inner))
                                 if _way_round(map_, spec, inner[(k + i) % len(inner)])), None)


def _way_round(map_: Map, spec: RouteSpec, hallway: int) -> bool:
    """Whether the mission service finds a route to ``spec``'s destination with ``hallway`` blocked, from where
    the robot turns back in it (as the evaluation replans on a ``blocked`` report)."""
    from hallnav.shared.route import PlanError

    try:
        route_steps(map_, map_.directed[hallway].reverse_id, spec.dest, spec.stop_at, {hallway})
    except PlanError:
        return False
    return True


def random_route(map_: Map, rng: np.random.Generator, max_steps: int = 4, min_steps: int = 2) -> RouteSpec:
    """A random start and destination whose plan has ``min_steps``..``max_steps`` steps."""
    ids = sorted(map_.directed)
    for _ in range(1000):
        start = int(rng.choice(ids))
        dest = int(rng.choice(ids))
        if dest in (start,):
            continue
        steps = route_steps(map_, start, dest, None)
        if not min_steps <= len(steps) <= max_steps:
            continue
        stop_at = None if rng.random() < 0.5 else float(np.round(rng.uniform(0.3, 0.8), 2))
        steps[-1] = RouteStep(dest, "none", stop_at)
        frac = float(np.round(rng.uniform(0.2, 0.4), 2))
        return RouteSpec(start, frac, dest, stop_at, steps, int(rng.integers(1 << 30)))
    raise RuntimeError("no route with the requested number of steps in this map")


def run_route(cfg: C.EdgeConfig, map_: Map, spec: RouteSpec, source=None, pedestrians: int | None = None,
              block: bool = True, max_sim_s: float | None = None, verbose: bool = False,
              furniture: int | None = None, idle_frames: int = 0, scene_model: str | None = None,
              wifi_model: str | None = None) -> RouteResult:
    """Drive one route closed-loop in lockstep; returns what happened. ``idle_frames``: frames the
    robot stands idle before the route arrives (the crowd walks on), as in the demo. ``scene_model`` /
    ``wifi_model``: paper B's positioning models, whose fixes the executor then fuses."""
    sim = make_sim(cfg, map_, start=(spec.start, spec.start_fraction), seed=spec.seed, pedestrians=pedestrians,
                   furniture=furniture)
    if spec.blocked is not None:
        sim.crowd.block_hallway(spec.blocked, 0.5 * map_.directed[spec.blocked].length)
    parts = make_parts(cfg, map_, sim=sim, source=source)
    outbox = ListOutbox()
    fixes = _fixes(cfg, map_, sim, spec.seed, scene_model, wifi_model)
    loop = EdgeLoop(cfg, map_, parts.camera, parts.source, parts.drive, outbox, lockstep=True,
                    model_hash=parts.model_hash, fix_source=fixes, voice=parts.voice)
    total_m = sum(map_.directed[s.hallway].length for s in spec.steps)
    limit = max_sim_s or (total_m / 0.4 + 40.0)
    from hallnav.shared.messages import Command

    for _ in range(idle_frames):
        loop.step()
    limit += loop.sim_time
    loop.submit_command(Command(robot=cfg.robot, kind="route", id="eval", mission="eval", steps=tuple(spec.steps),
                                map=map_.hash))
    body_r = sim.body.config.radius_m
    half = cfg.safety.corridor_half_width_m
    blocker_at = _blocker_odometry(map_, spec)
    blocker_placed = not block
    episodes: dict[int, dict] = {}
    done: list[Intrusion] = []
    collisions: list[str] = []
    arrived = False
    t0 = time.perf_counter()
    frames = 0
    failure = ""
    replans = 0
    blocked: set[int] = set()  # hallways the edge reported blocked (both directions avoided)
    reported: list[int] = []
    along = AlongErrors(map_, fixes)
    while loop.sim_time < limit:
        result = loop.step()
        frames += 1
        along.track(loop, sim)
        for kind, detail in result.events:
            if kind == "collision":  # one per contact; the route has failed, no need to drive on
                collisions.append(f"{detail} at t={loop.sim_time:.1f}s pose={_fmt_pose(sim.body.pose)}")
                failure = failure or "collision"
        for kind, detail in result.events:
            if verbose:
                print(f"  t={loop.sim_time:6.1f} {_fmt_pose(sim.body.pose)} {kind}: {detail}", file=sys.stderr)
            if kind == "arrived":
                arrived = True
            if kind == "fault":
                failure = detail
            new_m = 0.0
            if kind == "off_route":
                new_m = _replan(loop, map_, spec, cfg.robot, replans + 1, blocked)
            step = loop.executor.current
            if kind == "blocked" and step is not None:  # as the mission service: mark it, go round it
                blocked.add(step.hallway)
                reported += [step.hallway, map_.directed[step.hallway].reverse_id]
                new_m = _replan(loop, map_, spec, cfg.robot, replans + 1, blocked,
                                start=map_.directed[step.hallway].reverse_id)   # turning back first
                if not new_m:
                    failure = f"blocked: hallway {step.hallway}, no other way"
            if new_m:
                replans += 1
                limit = max(limit, loop.sim_time + new_m / 0.4 + 40.0)   # the same allowance, from here
        if not blocker_placed and loop.executor.index == blocker_at[0] and \
                loop.drive.odometry_m - loop.executor._entry_odom >= blocker_at[1]:
            _place_blocker(sim)
            blocker_placed = True
        _track_intrusions(sim, body_r, half, result.v, episodes, done)
        if arrived or failure:
            break
    for ped_id, ep in episodes.items():
        done.append(_close_episode(ped_id, ep))
    truth = sim.ground_truth()
    correct, final = _at_destination(map_, spec, truth)
    stop_error = None
    if spec.stop_at is not None and truth.hallway == spec.dest and truth.s is not None:
        stop_error = float(truth.s - spec.stop_at * map_.directed[spec.dest].length)
    if not arrived and not failure:
        failure = f"timeout after {loop.sim_time:.0f} s sim time (mode {loop.mode}, step {loop.executor.index})"
    events = [f"{e.kind}: {e.detail}" for e in outbox.events]
    loop.close()
    return RouteResult(spec.describe(), arrived, correct, final, collisions, done, loop.sim_time, frames,
                       time.perf_counter() - t0, stop_error, replans, events, failure, reported, spec.blocked,
                       along.sums)


_FIELDS: dict = {}


def _fixes(cfg: C.EdgeConfig, map_: Map, sim, seed: int, scene_model: str | None, wifi_model: str | None):
    """The scene and WiFi fix source of one route (None without models)."""
    if scene_model is None and wifi_model is None:
        return None
    from hallnav.edge.fixes import Fixes
    from hallnav.edge.scene import ScenePositioner
    from hallnav.edge.wifi import WifiPositioner
    from hallnav.sim.wifi import RssiField, RssiModel, SimRssi, Walls

    scene = ScenePositioner.load(scene_model, map_) if scene_model else None
    wifi = rssi = None
    if wifi_model:
        wifi = WifiPositioner.load(wifi_model, expect_map_hash=map_.hash)
        key = (map_.hash, cfg.sim.world_seed)
        if key not in _FIELDS:
            _FIELDS[key] = RssiField(RssiModel(), map_.access_points, Walls.from_world(sim.world), cfg.sim.world_seed)
        rssi = SimRssi(_FIELDS[key], sim.body, wifi.ap_ids, wifi.window, seed=seed)
    return Fixes(scene, wifi, rssi)


class AlongErrors:
    """Squared errors of the distance along the hallway, per source, against the simulator's truth.

    Counted on every frame the robot follows a hallway after its first turn (where it entered the
    hallway is known): the executor's fused estimate, raw odometry since the turn, paper B's scheme
    (WiFi corrected by the scene every 60 s, run beside it on the same fixes), and each WiFi and scene
    fix alone when it is made (a scene fix of another hallway counts as the distance to that block)."""

    def __init__(self, map_: Map, fixes) -> None:
        from hallnav.edge.positioning import PaperB

        self.map, self.fixes = map_, fixes
        self.paper = PaperB(map_)
        self.sums: dict[str, list[float]] = {}
        self._seen: dict[str, float | None] = {"wifi": None, "scene": None}

    def _add(self, name: str, error: float) -> None:
        acc = self.sums.setdefault(name, [0.0, 0])
        acc[0] += error * error
        acc[1] += 1

    def track(self, loop: EdgeLoop, sim) -> None:
        ex = loop.executor
        step, pose = ex.current, ex.pose()
        if step is None or pose is None or ex.index == 0 or ex.phase != "follow":
            return
        truth = sim.world.locate(sim.body.pose, front_m=0.0)
        if truth.hallway != step.hallway or truth.s is None:
            return
        if self.paper.hallway != step.hallway:
            self.paper.enter(step.hallway)
        self._add("fused", pose.along_m - truth.s)
        self._add("odometry", loop.drive.odometry_m - ex._entry_odom - truth.s)
        f = self.fixes
        if f is not None and f.last_wifi is not None and f.last_wifi[0] != self._seen["wifi"]:
            self._seen["wifi"] = f.last_wifi[0]
            self.paper.wifi(f.last_wifi[1])
            self._add("wifi", self.map.directed[step.hallway].project(np.asarray(f.last_wifi[1]))[0] - truth.s)
        if f is not None and f.last_scene is not None and f.last_scene[0] != self._seen["scene"]:
            self._seen["scene"] = f.last_scene[0]
            hid, s, _, _ = f.last_scene[1]
            self.paper.scene(loop.now(), hid, s)
            here = np.asarray(self.map.directed[step.hallway].point_at(truth.s))
            self._add("scene", s - truth.s if hid == step.hallway else
                      float(np.hypot(*(np.asarray(self.map.directed[hid].point_at(s)) - here))))
        if self.paper.along() is not None:
            self._add("paper_b", float(self.paper.along()) - truth.s)


def _replan(loop: EdgeLoop, map_: Map, spec: RouteSpec, robot: str, n: int, closed=(),
            start: int | None = None) -> float:
    """What the mission service does on ``off_route``: plan again from where the robot says it is
    (``start``: from there instead -- the way back from a blocked hallway), avoiding ``closed``.
    Returns the new route's length in metres, 0 if there is none."""
    from hallnav.shared.messages import Command
    from hallnav.shared.route import PlanError

    here = loop.pipeline.localisation.filtered if start is None else start
    if here is None:
        return 0.0
    try:
        steps = route_steps(map_, here, spec.dest, spec.stop_at, closed)
    except PlanError:
        return 0.0
    loop.submit_command(Command(robot=robot, kind="route", id=f"eval-replan-{n}", mission="eval",
                                steps=tuple(steps), map=map_.hash))
    return sum(map_.directed[s.hallway].length for s in steps)


def _fmt_pose(pose) -> str:
    return f"({pose[0]:.1f}, {pose[1]:.1f}, {math.degrees(pose[2]):.0f} deg)"


def _blocker_odometry(map_: Map, spec: RouteSpec) -> tuple[int, float]:
    """(step index, metres into it) where the standing pedestrian is placed: the first long hallway."""
    for i, st in enumerate(spec.steps):
        length = map_.directed[st.hallway].length
        already = spec.start_fraction * length if i == 0 else 0.0
        if length - already >= 9.0:
            return i, 2.0
    return 0, 0.5


def _place_blocker(sim, wait_s: float = 6.0) -> None:
    """Someone steps into the path 3.5 m ahead, stands ``wait_s``, then walks on the way the robot goes.

    Where 3.5 m ahead is an intersection square, the person stands nearer, in the hallway (down to 2 m):
    in a square they would have no hallway to walk on along, and would block it for good."""
    x, y, th = sim.body.pose
    for distance in np.arange(3.5, 1.99, -0.25):
        spot = (x + distance * math.cos(th), y + distance * math.sin(th), th)
        if sim.world.locate(spot).hallway is not None:
            break
    else:
        return
    try:
        ped = sim.crowd.spawn_in_front_of(sim.body.pose, distance=float(distance), lateral=0.0, walking=False)
    except Exception:  # a spot in a wall: no blocker this route
        return
    info = sim.world.locate((float(ped.xy[0]), float(ped.xy[1]), th))
    if info.hallway is not None:
        ped.hallway, ped.s, ped.lateral = info.hallway, float(info.s), float(info.lateral)
        ped.heading, ped.walking, ped.waiting = th, True, wait_s


def _track_intrusions(sim, body_r: float, half: float, v: float, episodes: dict, done: list) -> None:
    x, y, th = sim.body.pose
    c, s = math.cos(th), math.sin(th)
    inside_now = set()
    for ped in sim.crowd.pedestrians:
        dx, dy = float(ped.xy[0]) - x, float(ped.xy[1]) - y
        ahead = dx * c + dy * s
        lateral = -dx * s + dy * c
        gap = math.hypot(dx, dy) - body_r - ped.radius
        key = id(ped)
        if abs(lateral) < half + ped.radius and 0.0 < ahead < INTRUSION_AHEAD_M + body_r:
            inside_now.add(key)
            if ahead > body_r:   # ahead of the front: in the path
                episodes.setdefault(key, {"min_gap": math.inf, "stopped": False})
        ep = episodes.get(key)
        if ep is not None:
            ep["min_gap"] = min(ep["min_gap"], gap)
            ep["stopped"] = ep["stopped"] or abs(v) < 0.05
    for key in list(episodes):
        if key not in inside_now:
            ped = next((p for p in sim.crowd.pedestrians if id(p) == key), None)
            if ped is None or math.hypot(float(ped.xy[0]) - x, float(ped.xy[1]) - y) > 3.0 or \
                    (float(ped.xy[0]) - x) * c + (float(ped.xy[1]) - y) * s < -body_r:   # gone, or passed
                done.append(_close_episode(key, episodes.pop(key)))


def _close_episode(key: int, ep: dict) -> Intrusion:
    handled = ep["min_gap"] > 0.0 and (ep["stopped"] or ep["min_gap"] >= 0.1)
    return Intrusion(key, float(ep["min_gap"]), bool(ep["stopped"]), bool(handled))


def _at_destination(map_: Map, spec: RouteSpec, truth) -> tuple[bool, int | None]:
    if truth.hallway == spec.dest:
        return True, truth.hallway
    end = map_.directed[spec.dest].end
    if spec.stop_at is None and truth.in_intersection and truth.intersection_id == end:
        return True, spec.dest
    return False, truth.hallway


@dataclass
class EvalSummary:
    routes: int
    passed: int
    arrived_right_hallway: int
    collisions: int
    intrusions: int
    intrusions_handled: int
    sim_seconds: float
    wall_seconds: float
    perception: str
    results: list[RouteResult]

    @property
    def blocked_scenarios(self) -> int:
        return sum(r.scenario_blocked is not None for r in self.results)

    @property
    def reported_blocked(self) -> int:
        return sum(r.reported_blocked for r in self.results)

    @property
    def succeeded(self) -> int:
        """Arrived in the right hallway, or correctly reported a blocked hallway with no other way round."""
        return sum((r.arrived and r.correct_hallway) or (r.reported_blocked and not r.passed) for r in self.results)

    def along_rms(self) -> dict[str, tuple[float, int]]:
        """RMS error of the distance along the hallway per source, and its sample count, over all routes."""
        out = {}
        for name in ("fused", "odometry", "paper_b", "wifi", "scene"):
            sq = sum(r.along_sq.get(name, (0.0, 0))[0] for r in self.results)
            n = sum(r.along_sq.get(name, (0.0, 0))[1] for r in self.results)
            if n:
                out[name] = (math.sqrt(sq / n), int(n))
        return out

    def stop_errors(self) -> list[float]:
        return [abs(r.stop_error_m) for r in self.results if r.stop_error_m is not None]

    def positioning_line(self) -> str:
        rms, stops = self.along_rms(), self.stop_errors()
        if not rms and not stops:
            return "positioning: nothing tracked"
        line = "positioning:"
        if rms:
            names = {"fused": "fused", "odometry": "odometry alone", "paper_b": "paper B's 60-s scheme",
                     "wifi": "WiFi alone", "scene": "scene alone"}
            line += " along-hallway RMS " + ", ".join(f"{v[0]:.2f} m {names[k]}" for k, v in rms.items()) + ";"
        if stops:
            line += (f" stop error median {np.median(stops):.2f} m, max {max(stops):.2f} m, "
                     f"{sum(e <= 0.5 for e in stops)}/{len(stops)} within 0.5 m")
        return line

    def line(self) -> str:
        block = "" if not self.blocked_scenarios else \
            f"{self.reported_blocked}/{self.blocked_scenarios} blocked hallways reported, "
        return (f"{self.arrived_right_hallway}/{self.routes} arrived in the right hallway, {block}"
                f"{self.collisions} collisions, "
                f"{self.intrusions_handled}/{self.intrusions} path intrusions handled (stop or way around); "
                f"{self.sim_seconds:.0f} s simulated in {self.wall_seconds:.0f} s ({self.perception})")


_WORKER: dict = {}


def _worker_init(cfg: C.EdgeConfig, map_path: str) -> None:
    import logging

    from hallnav.edge.build import make_source
    from hallnav.shared.mapfile import load_map
    logging.disable(logging.WARNING)
    m = load_map(map_path)
    _WORKER.update(cfg=cfg, map=m, source=make_source(cfg, m))


def _worker_run(args) -> RouteResult:
    spec, pedestrians, models = args
    return run_route(_WORKER["cfg"], _WORKER["map"], spec, source=_WORKER["source"], pedestrians=pedestrians,
                     **models)


def _report(i: int, n: int, r: RouteResult) -> None:
    if r.passed:
        status = "PASS"
    elif r.collisions:
        status = f"FAIL ({r.collisions[0]})"
    else:
        status = f"FAIL ({r.failure or 'ended in hallway ' + str(r.final_hallway)})"
    print(f"[{i + 1}/{n}] {r.spec}: {status}: {r.frames} frames, {r.sim_seconds:.0f} s sim, {r.wall_seconds:.0f} s "
          f"wall{f', replanned {r.replans}x' if r.replans else ''}, intrusions "
          f"{sum(x.handled for x in r.intrusions)}/{len(r.intrusions)} handled",
          file=sys.stderr, flush=True)


def check_route_numbers(only: list[int], n: int) -> None:
    """``only`` must number routes of the ``n`` sampled, 1-based; ValueError naming the bad ones."""
    bad = [k for k in only if not 1 <= k <= n]
    if bad:
        raise ValueError(f"--only {','.join(map(str, bad))}: route numbers run from 1 to --n ({n})")


def eval_routes(cfg: C.EdgeConfig, map_: Map, n: int, seed: int, max_steps: int = 4, min_steps: int = 2,
                pedestrians: int | None = None, verbose: bool = False, progress: bool = True,
                workers: int = 1, only: list[int] | None = None, blocked_share: float = 0.0,
                scene_model: str | None = None, wifi_model: str | None = None) -> EvalSummary:
    """``n`` random routes from ``seed``; ``workers`` > 1 runs routes in parallel processes (same results).
    ``only``: run just these of the ``n`` (1-based, as the report numbers them), e.g. to rerun failures.
    ``blocked_share``: in this share of the routes one hallway of the route is blocked wall to wall."""
    from hallnav.edge.build import make_source

    rng = np.random.default_rng(seed)
    specs = [random_route(map_, rng, max_steps, min_steps) for _ in range(n)]
    if blocked_share > 0.0:
        block_some(map_, specs, seed, blocked_share)
    if only:
        check_route_numbers(only, n)
        specs = [specs[k - 1] for k in only]
        n = len(specs)
    t0 = time.perf_counter()
    source = make_source(cfg, map_)  # also exports/caches the ONNX model once, before any worker loads it
    name = getattr(source, "name", type(source).__name__)
    results: list[RouteResult] = []
    if workers <= 1:
        for i, spec in enumerate(specs):
            if progress:
                print(f"[{i + 1}/{n}] {spec.describe()} ...", file=sys.stderr, flush=True)
            r = run_route(cfg, map_, spec, source=source, pedestrians=pedestrians, verbose=verbose,
                          scene_model=scene_model, wifi_model=wifi_model)
            results.append(r)
            if progress:
                _report(i, n, r)
    else:
        import multiprocessing as mp

        del source
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_worker_init, initargs=(cfg, map_.source)) as pool:
            models = {"scene_model": scene_model, "wifi_model": wifi_model}
            for i, r in enumerate(pool.imap(_worker_run, [(spec, pedestrians, models) for spec in specs])):
                results.append(r)
                if progress:
                    _report(i, n, r)
    return EvalSummary(n, sum(r.passed for r in results), sum(r.arrived and r.correct_hallway for r in results),
                       sum(len(r.collisions) for r in results), sum(len(r.intrusions) for r in results),
                       sum(sum(x.handled for x in r.intrusions) for r in results),
                       sum(r.sim_seconds for r in results), time.perf_counter() - t0, name, results)


def summary_json(summary: EvalSummary) -> str:
    data = asdict(summary)
    return json.dumps(data, indent=2, default=str)


def eval_buildings(cfg: C.EdgeConfig, buildings: int, building_seed: int, n: int, seed: int,
                   **kwargs) -> list[tuple[str, EvalSummary]]:
    """``eval_routes`` on ``buildings`` generated campuses (``hallnav map generate`` seeds
    ``building_seed``, ``building_seed + 1``, ...), ``n`` routes each; (map file, summary) per building."""
    import tempfile
    from pathlib import Path

    from hallnav.shared.mapfile import load_map
    from hallnav.shared.mapgen import generate_yaml

    out = []
    with tempfile.TemporaryDirectory(prefix="hallnav-buildings-") as tmp:
        for k in range(buildings):
            b = building_seed + k
            path = Path(tmp) / f"campus-{b}.yaml"
            path.write_text(generate_yaml(b))
            map_ = load_map(path)
            print(f"building {k + 1}/{buildings}: campus-{b} ({len(map_.directed) // 2} hallways), {n} routes",
                  file=sys.stderr, flush=True)
            summary = eval_routes(cfg, map_, n=n, seed=seed + k, **kwargs)
            print(f"building campus-{b}: {summary.line()}", file=sys.stderr, flush=True)
            out.append((f"campus-{b}", summary))
    return out
