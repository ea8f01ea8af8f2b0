"""The three scenarios of `hallnav bench chaos`: offboard killed mid-mission, router killed, camera stalled.

Each returns its checks and figures; the offboard and router ones drive a
``Rig`` (chaos_rig), the camera one runs the real EdgeLoop in this process.
"""

from __future__ import annotations

import argparse
import random
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hallnav.deploy.chaos_checks import Check, _events_line, _events_ok, _stats, compare_events
from hallnav.deploy.chaos_rig import FINAL, MOVING_MODES, ROBOT, ChaosError, Rig, Watch, _wait
from hallnav.shared import paths

DETOUR_FACTOR, DETOUR_SLACK_M = 1.1, 3.0   # driven > 1.1 x planned + 3 m: the mission went another way


@dataclass
class MissionRun:
    id: str
    dest: str
    route_m: float
    started: float
    ended: float | None = None
    state: str = "sent"
    kills: int = 0
    planned_kills: int = 0
    odometry_start: float | None = None
    odometry_end: float | None = None

    @property
    def driven_m(self) -> float | None:
        if self.odometry_start is None or self.odometry_end is None:
            return None
        return self.odometry_end - self.odometry_start

    def detour(self) -> bool:
        """Drove clearly more than planned (the plan counts the start hallway in full, so it is an upper bound)."""
        return self.driven_m is not None and self.driven_m > DETOUR_FACTOR * self.route_m + DETOUR_SLACK_M

    def to_dict(self) -> dict:
        d = asdict(self)
        d["wall_s"] = None if self.ended is None else round(self.ended - self.started, 2)
        d["driven_m"] = None if self.driven_m is None else round(self.driven_m, 1)
        d["detour"] = self.detour()
        return d


# --- scenario: offboard killed mid-mission ----------------------------------------------------


@dataclass
class KillRecord:
    mission: str
    at_s: float             # since the scenario started
    offboard_up_s: float    # kill -> the new offboard's liveliness
    resume_s: float | None  # restart (process spawned) -> the robot driving its mission again
    held: bool              # the edge stopped while the offboard was gone


def _moving_since(watch: Watch, mission: str, t: float) -> float | None:
    for when, s in watch.since("status", t):
        if s.mission == mission and s.mode in MOVING_MODES and s.v_cmd + abs(s.w_cmd) > 0.0:
            return when
    return None


def _in_state(rig: Rig, mission: str, states: tuple[str, ...]) -> Callable[[], bool]:
    return lambda: rig.watch.mission_state(mission) in states


def _wait_kill_moment(rig: Rig, mission: str, args: argparse.Namespace, rng: random.Random) -> None:
    """Until a random moment ``--kill-after`` from now, or the edge's next ``--kill-on`` event; sooner if
    the mission ends."""
    ended, t_from = _in_state(rig, mission, FINAL), time.monotonic()
    if args.kill_on:
        _wait(lambda: rig.watch_event(args.kill_on, t_from) or ended(), args.mission_timeout,
              f"a {args.kill_on} event", rig.check_alive)
        return
    delay = rng.uniform(*args.kill_after)
    _wait(lambda: time.monotonic() >= t_from + delay or ended(), delay + 5, "the kill moment", rig.check_alive)


def _settle_events(rig: Rig, timeout: float = 10.0) -> dict:
    """Compare published and stored events, waiting up to ``timeout`` for the last commits to show."""
    deadline = time.monotonic() + timeout
    while True:
        published = [e for _t, e in rig.watch.since("events")]
        rows, has_boot = rig.stored_events()
        result = compare_events(published, rows, has_boot)
        if (result["missing"] == 0 and result["gaps"] == 0) or time.monotonic() > deadline:
            return result
        time.sleep(0.5)


def scenario_offboard(rig: Rig, args: argparse.Namespace, say: Callable[[str], None]) -> tuple[list[Check], dict]:
    rng = random.Random(args.seed)
    rig.up()
    t0 = time.monotonic()
    missions: list[MissionRun] = []
    kills: list[KillRecord] = []
    previous = None
    deadline = t0 + args.timeout
    while len(kills) < args.kills or not missions or missions[-1].ended is None:
        if time.monotonic() > deadline:
            say(f"time-out after {args.timeout:.0f} s")
            break
        current = missions[-1] if missions and missions[-1].ended is None else None
        if current is None:
            if len(kills) >= args.kills:
                break
            dest = rig.pick_destination(rng, previous)
            route = rig.route_m(dest)
            mission = rig.goto(dest)
            current = MissionRun(mission, dest, route, time.monotonic(),
                                 planned_kills=min(rng.randint(1, args.kills_per_mission), args.kills - len(kills)),
                                 odometry_start=rig.odometry())
            missions.append(current)
            previous = dest
            say(f"mission {mission}: goto {dest} ({route:.0f} m planned)")
        try:
            _wait(_in_state(rig, current.id, ("underway", *FINAL)), args.mission_timeout,
                  f"mission {current.id} underway", rig.check_alive)
        except ChaosError as exc:
            current.state, current.ended = f"not underway ({exc})", time.monotonic()
            continue
        if current.kills < current.planned_kills and rig.watch.mission_state(current.id) == "underway":
            _wait_kill_moment(rig, current.id, args, rng)
            if rig.watch.mission_state(current.id) == "underway":
                kills.append(_kill_offboard(rig, current, t0, args, say))
                current.kills += 1
                continue
        state = rig.watch.mission_state(current.id)
        if state in FINAL or current.kills >= current.planned_kills:
            try:
                left = current.started + args.mission_timeout - time.monotonic()
                _wait(_in_state(rig, current.id, FINAL), max(1.0, left), f"mission {current.id} to end",
                      rig.check_alive)
            except ChaosError:
                pass
            current.ended, current.odometry_end = time.monotonic(), rig.odometry()
            current.state = rig.watch.mission_state(current.id) or "?"
            if current.state != "arrived" and current.state in FINAL:
                say(f"mission {current.id}: {current.state}")
            elif current.state == "arrived":
                say(f"mission {current.id}: arrived after {current.ended - current.started:.1f} s, "
                    f"{current.driven_m:.0f} m driven of {current.route_m:.0f} planned"
                    f"{' (a detour)' if current.detour() else ''}; {current.kills} kill(s) during it")
            else:
                current.state = f"timed out ({current.state})"
                say(f"mission {current.id}: no end within {args.mission_timeout:.0f} s")
    for m in missions:
        if m.ended is None:
            m.ended, m.state = time.monotonic(), f"unfinished ({rig.watch.mission_state(m.id)})"
    events = _settle_events(rig)
    arrived = sum(m.state == "arrived" for m in missions)
    resumes = [k.resume_s for k in kills if k.resume_s is not None]
    ups = [k.offboard_up_s for k in kills]
    checks = [
        Check("offboard: kills done", len(kills) == args.kills, f"{len(kills)} of {args.kills} SIGKILLs mid-mission, "
              f"restart {args.restart_sec:g} s later; offboard up again after kill: {_stats(ups)}"),
        Check("offboard: every mission resumes after each restart", len(resumes) == len(kills),
              f"{len(resumes)}/{len(kills)} resumed; restart -> robot driving again: {_stats(resumes)}; "
              f"held while down: {sum(k.held for k in kills)}/{len(kills)}"),
        Check("offboard: every mission arrives", bool(missions) and arrived == len(missions),
              f"{arrived}/{len(missions)} arrived"
              + "".join(f"; {m.id} ({m.dest}) {m.state}" for m in missions if m.state != "arrived")),
        Check("offboard: 0 events missing from the log", _events_ok(events), _events_line(events)),
        Check("offboard: no detour after a restart", not any(m.detour() for m in missions),
              "driven / planned m: " + ", ".join(
                  f"{m.id} {'?' if m.driven_m is None else f'{m.driven_m:.0f}'}/{m.route_m:.0f}"
                  + (f" (detour, {m.kills} kill(s))" if m.detour() else "") for m in missions)),
    ]
    return checks, {"missions": [m.to_dict() for m in missions], "kills": [asdict(k) for k in kills],
                    "events": events}


def _kill_offboard(rig: Rig, mission: MissionRun, t0: float, args, say) -> KillRecord:
    victim = rig.offboard
    t_kill = rig.kill(victim)
    # systemd: Restart=on-failure, RestartSec -- the same command line on the same database.
    time.sleep(args.restart_sec)
    t_spawn = rig.start_offboard()
    t_up = _wait(lambda: next((t for t, alive in rig.watch.since("offboard_alive", t_spawn) if alive), None),
                 90, "the restarted offboard's liveliness", rig.check_alive)
    resumed = None
    try:
        resumed = _wait(lambda: _moving_since(rig.watch, mission.id, t_spawn) or
                        (time.monotonic() if rig.watch.mission_state(mission.id) in FINAL else None),
                        args.mission_timeout, f"mission {mission.id} to go on", rig.check_alive)
    except ChaosError as exc:
        say(f"  {exc}")
    held = any(s.mode == "stopped" or (s.v_cmd == 0.0 and s.w_cmd == 0.0)
               for _t, s in rig.watch.since("status", t_kill) if resumed is None or _t < resumed)
    record = KillRecord(mission.id, round(t_kill - t0, 2), round(t_up - t_kill, 2),
                        None if resumed is None else round(resumed - t_spawn, 2), held)
    say(f"kill {rig.starts['offboard'] - 1}: offboard SIGKILLed during {mission.id}; up again after "
        f"{record.offboard_up_s:.1f} s, robot driving again {record.resume_s} s after the restart")
    return record


# --- scenario: router killed mid-mission -------------------------------------------------------


def scenario_router(rig: Rig, args: argparse.Namespace, say: Callable[[str], None]) -> tuple[list[Check], dict]:
    rig.up()
    lengths = {n: rig.route_m(n) for n in rig.map.places}
    fits = [n for n in lengths if lengths[n] <= args.max_route]
    # The longest route that fits: it leaves driving to do after the outage.
    dest = max(fits, key=lambda n: lengths[n]) if fits else min(lengths, key=lambda n: lengths[n])
    odometry_start = rig.odometry() or 0.0
    mission = rig.goto(dest)
    say(f"mission {mission}: goto {dest} ({lengths[dest]:.0f} m planned)")
    _wait(lambda: rig.watch.mission_state(mission) == "underway", args.mission_timeout, "the mission underway",
          rig.check_alive)
    t_drive = _wait(lambda: _moving_since(rig.watch, mission, 0.0), 30, "the robot to drive", rig.check_alive)
    drive_s = random.Random(args.seed).uniform(*args.kill_after)
    _wait(lambda: time.monotonic() > t_drive + drive_s, drive_s + 5, "driving a while", rig.check_alive)
    before = rig.watch.last_status()
    t_kill = rig.kill(rig.router)
    say(f"router SIGKILLed at odometry {before.odometry_m:.1f} m; down for {args.outage:g} s")
    time.sleep(args.outage)   # the outage itself, not a readiness wait
    t_back = rig.start_router()
    say(f"router listening again after {t_back - t_kill:.1f} s")
    first = _wait(lambda: next(iter(rig.watch.since("status", t_back)), None), 60,
                  "a status through the restarted router", rig.check_alive)
    t_first, status = first
    t_offboard = _wait(lambda: next((t for t, a in rig.watch.since("offboard_alive", t_back) if a), None), 60,
                       "the offboard's liveliness again", rig.check_alive)
    t_moving = None
    try:
        t_moving = _wait(lambda: _moving_since(rig.watch, mission, t_back), args.mission_timeout,
                         "the robot to drive again", rig.check_alive)
    except ChaosError as exc:
        say(str(exc))
    state = None
    try:
        _wait(lambda: rig.watch.mission_state(mission) in FINAL, args.mission_timeout, "the mission to end",
              rig.check_alive)
    except ChaosError as exc:
        say(str(exc))
    state = rig.watch.mission_state(mission)
    t_end = time.monotonic()
    driven = (rig.odometry() or 0.0) - odometry_start
    events = _settle_events(rig)
    # What the edge did while nobody could reach it: odometry over the outage, its first statuses
    # after the restart, its link events (stored by the offboard, seen by us, or in its own log).
    after = [s for t, s in rig.watch.since("status", t_back) if t_moving is None or t <= t_moving]
    odo_gain = status.odometry_m - before.odometry_m
    held_status = [s for s in after if s.mode == "stopped" and "offboard link" in s.safety_reason]
    rows, _has_boot = rig.stored_events()
    stored_kinds = Counter(k for _b, _s, _t, k in rows)
    seen_kinds = Counter(e.kind for _t, e in rig.watch.since("events", t_kill))
    log_lines = [line for line in (rig.edge.log_path.read_text(errors="replace").splitlines() if rig.edge else [])
                 if "link_lost" in line or "link_restored" in line]
    link_lost = stored_kinds["link_lost"] or seen_kinds["link_lost"] or any("link_lost" in x for x in log_lines)
    cruise = 0.8
    checks = [
        Check("router: the edge holds the robot while the router is down",
              odo_gain < 1.5 and bool(link_lost),
              f"outage {t_back - t_kill:.1f} s; odometry +{odo_gain:.2f} m over it (driving on would be "
              f"~{cruise * (t_first - t_kill):.0f} m at cruise); first status after the restart: mode "
              f"{status.mode}, reason {status.safety_reason!r}; statuses naming the offboard link: "
              f"{len(held_status)}; link_lost stored {stored_kinds['link_lost']}, seen {seen_kinds['link_lost']}, "
              f"in the edge log {sum('link_lost' in x for x in log_lines)}; link_restored stored "
              f"{stored_kinds['link_restored']}, seen {seen_kinds['link_restored']}, in the edge log "
              f"{sum('link_restored' in x for x in log_lines)}"),
        Check("router: the mission arrives after the router is back", state == "arrived",
              f"mission {state}; router back -> offboard alive {t_offboard - t_back:.1f} s, -> robot driving "
              f"{'never' if t_moving is None else f'{t_moving - t_back:.1f} s'}, -> mission end "
              f"{t_end - t_back:.1f} s; {driven:.0f} m driven of {lengths[dest]:.0f} planned"),
        Check("router: 0 events missing from the log", _events_ok(events),
              _events_line(events) + " (published: as seen here, where nothing arrives during the outage)"),
    ]
    data = {"mission": mission, "dest": dest, "state": state, "planned_m": round(lengths[dest], 1),
            "driven_m": round(driven, 1), "outage_s": round(t_back - t_kill, 2), "events": events,
            "odometry_gain_m": round(odo_gain, 3), "first_status_after": {"mode": status.mode,
                                                                         "reason": status.safety_reason},
            "statuses_naming_link": len(held_status), "offboard_alive_after_s": round(t_offboard - t_back, 2),
            "driving_after_s": None if t_moving is None else round(t_moving - t_back, 2),
            "end_after_s": round(t_end - t_back, 2), "link_lost": {"stored": stored_kinds["link_lost"],
                                                                  "seen": seen_kinds["link_lost"]},
            "link_restored": {"stored": stored_kinds["link_restored"], "seen": seen_kinds["link_restored"]},
            "edge_log": log_lines[-6:]}
    return checks, data


# --- scenario: the camera stops delivering frames ----------------------------------------------


def scenario_camera(args: argparse.Namespace, say: Callable[[str], None]) -> tuple[list[Check], dict]:
    """The real EdgeLoop, sim camera and sim body in this process at wall-clock pace; stall the camera."""
    from hallnav.edge.build import make_parts
    from hallnav.edge.camera import SimCamera
    from hallnav.edge.config import load_edge_config
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.shared import messages as M
    from hallnav.shared.mapfile import load_map
    from hallnav.shared.route import plan_route
    from hallnav.sim.simulation import make_sim

    rng = random.Random(args.seed)
    cfg = load_edge_config(paths.shipped("deploy/config/edge.yaml"),
                           {"robot": ROBOT, "map": str(Path(args.map).resolve()), "perception": {"type": "sim_oracle"},
                            "sim": {"pedestrians": 0, "furniture": 0, "lockstep": False, "seed": args.seed}})
    map_ = load_map(cfg.map)
    sim = make_sim(cfg, map_)
    parts = make_parts(cfg, map_, sim=sim)
    outbox = ListOutbox()
    loop = EdgeLoop(cfg, map_, parts.camera, parts.source, parts.drive, outbox, lockstep=False)
    period, stale = loop.period_s, cfg.safety.stale_frames
    camera = parts.camera
    if not isinstance(camera, SimCamera):
        raise ChaosError(f"camera scenario: expected the sim camera, got {type(camera).__name__}")
    start = int(cfg.sim.start[0]) if cfg.sim.start else 1
    dest = max(map_.places, key=lambda n: plan_route(map_, start, n).length)
    plan = plan_route(map_, start, dest)
    loop.submit_command(M.Command(robot=ROBOT, kind="route", id="chaos-camera", mission="chaos-camera",
                                  steps=plan.steps, map=map_.hash))
    parts.camera.connect()
    runs: list[dict] = []

    def step() -> tuple[float, float, Any]:
        t_start = time.monotonic()
        result = loop.step()
        t_end = time.monotonic()
        left = period - (t_end - t_start)
        if left > 0:
            time.sleep(left)   # the node's pacing of the sim camera: one frame per period
        return t_start, t_end, result

    def drive_until(predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            _a, _b, r = step()
            if predicate(r):
                return True
        return False

    try:
        for k in range(args.stalls):
            if not drive_until(lambda r: r.v >= 0.6 * cfg.control.cruise_mps and r.mode == "following", 30.0):
                runs.append({"stall": k + 1, "error": "the robot did not get up to speed"})
                break
            until = time.monotonic() + rng.uniform(0.5, 2.0)
            drive_until(lambda r, u=until: time.monotonic() >= u, 5.0)
            _t, _t, result = step()
            while result.perceived is None:   # the last frame: stall right after one was perceived
                _t, _t, result = step()
            t_prediction = loop.last_prediction_at or time.monotonic()   # the loop's clock at this pace
            t_capture = time.monotonic() - (time.time_ns() - result.perceived.t_capture_ns) / 1e9
            v0 = result.v
            camera.stalled = True
            t_decision = t_zero = None
            missed = missed_at_decision = 0
            deadline = time.monotonic() + 10.0
            while (t_decision is None or t_zero is None) and time.monotonic() < deadline:
                _a, t_out, r = step()
                missed += not r.frame
                if t_decision is None and r.safety == "stop" and "stale" in r.reason:
                    t_decision, missed_at_decision = t_out, missed
                if t_zero is None and r.v == 0.0 and r.w == 0.0:
                    t_zero = t_out
            camera.stalled = False
            recovered = drive_until(lambda r: r.v > 0.2, 10.0)

            def periods(t_end: float | None, t_from: float) -> float | None:
                return None if t_end is None else round((t_end - t_from) / period, 2)

            run = {"stall": k + 1, "speed_mps": round(v0, 2),
                   "stop_after_prediction_periods": periods(t_decision, t_prediction),
                   "stop_after_capture_periods": periods(t_decision, t_capture),
                   "missed_frames_at_stop": missed_at_decision if t_decision is not None else None,
                   "zero_speed_after_capture_periods": periods(t_zero, t_capture),
                   "braking_periods_expected": round(v0 / cfg.drive.decel_mps2 / period, 1),
                   "recovered": recovered}
            runs.append(run)
            say(f"camera stall {k + 1} at {v0:.2f} m/s: stop (target velocity 0) "
                f"{run['stop_after_prediction_periods']} periods after the last prediction, "
                f"{run['stop_after_capture_periods']} after the last frame's capture "
                f"({missed_at_decision} frames missed); wheels at zero after "
                f"{run['zero_speed_after_capture_periods']}; drives on when frames are back: {recovered}")
        loop.submit_command(M.Command(robot=ROBOT, kind="cancel", id="chaos-cancel", sender="chaos"))
        step()
    finally:
        loop.halt()
        loop.close()
        parts.camera.disconnect()
    def figures(key: str) -> list[float]:
        return [r[key] for r in runs if r.get(key) is not None]

    def spread(values: list[float]) -> str:
        return "n/a" if not values else f"median {statistics.median(values):.2f}, max {max(values):.2f}"

    after_pred, after_capture = figures("stop_after_prediction_periods"), figures("stop_after_capture_periods")
    zeros = figures("zero_speed_after_capture_periods")
    missing = figures("missed_frames_at_stop")
    # The rule: no new prediction for stale_frames periods -> stop. The loop looks once per iteration,
    # and with no frame an iteration is one read timeout (a period) long, so the stop is due on the
    # iteration of the stale_frames-th missing frame: just under stale_frames + 1 periods after the last
    # prediction. Half a period more is allowed for scheduling on a busy machine.
    limit = stale + 1.5
    ok = len(after_pred) == args.stalls and max(after_pred) <= limit and max(missing) <= stale
    checks = [
        Check(f"camera: stop within {stale:g} missing frames", ok,
              f"{len(after_pred)}/{args.stalls} stalls stopped, on missing frame {spread(missing)} (limit {stale:g}); "
              f"stop (target velocity 0) {spread(after_pred)} periods of {period * 1000:.0f} ms after the last "
              f"prediction (limit {limit:g}), {spread(after_capture)} after the last frame's capture; wheels at "
              f"zero {spread(zeros)} periods after it (braking from cruise at {cfg.drive.decel_mps2:g} m/s2: "
              f"{cfg.control.cruise_mps / cfg.drive.decel_mps2 / period:.1f} periods)"),
        Check("camera: the robot drives on when frames come back", bool(runs) and all(r.get("recovered") for r in runs),
              f"{sum(bool(r.get('recovered')) for r in runs)}/{len(runs)} stalls"),
    ]
    return checks, {"period_s": period, "stale_frames": stale, "runs": runs}
