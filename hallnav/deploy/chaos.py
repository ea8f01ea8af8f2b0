"""`hallnav bench chaos`: kill the services mid-mission and check that the system recovers.

Usage:
    hallnav bench chaos                                  # all three scenarios, 20 offboard kills
    hallnav bench chaos --scenario offboard --kills 2
    hallnav bench chaos --scenario router --outage 5 --json chaos.json
    hallnav bench chaos --scenario camera --stalls 5
    hallnav bench chaos --scenario offboard --kills 1 --kill-on turn_start   # a restart mid-turn
    hallnav bench chaos --logs chaos-logs/               # keep the configs, service logs and databases

Each process scenario runs the deployment as separate OS processes on
loopback: ``hallnav router`` with the shipped logins and access control
(deploy/zenoh/router.json5) on a free port, ``hallnav offboard`` (the shipped
offboard.yaml, its database in the work folder) and one edge ``r1`` on the
simulator with ground-truth perception (sim_oracle), an empty building and
the sim at wall-clock pace (``--pace lockstep`` runs it as fast as the CPU
goes). This process watches as the operator login: the mission telemetry,
the edge's status and events, and both liveliness tokens.

- offboard: missions one after another between the map's places; during
  them the offboard is killed with SIGKILL ``--kills`` times at random
  moments and started again as systemd would (same command, same database,
  ``--restart-sec`` later). Checks: every mission resumes and arrives; every
  event the edge published is in the offboard's SQLite log once (matched by
  (boot, seq) where the edge numbers its events, else by (t_ns, kind)), and
  no number of the edge's sequence is missing there; no mission drives
  clearly further than planned (more than 1.1 x + 3 m: a detour).
- router: a mission underway, the router killed with SIGKILL and started
  again on the same port ``--outage`` seconds later. Checks: the edge holds
  the robot while the offboard is out of reach (its link policy: odometry
  over the outage, its status and its link_lost event), and the mission
  arrives once the router is back; the events of the outage reach the log.
- camera: the camera stops delivering frames mid-route. The edge process
  has no fault hook for its camera, so this runs in this process: the real
  EdgeLoop with the sim camera and sim body at wall-clock pace. Check: the
  stop (zero target velocity) comes by the stale rule's ``stale_frames``-th
  missing frame; its time after the last frame, in frame periods, is
  printed (3 to 4: the rule waits 3 periods, the loop notices on its next
  iteration), and the robot drives on once frames come back.

It prints every check with PASS/FAIL and its figures, and the machine it ran
on; ``--json FILE`` writes them all. Exit status 0 only when every check
passes; every process it started is stopped at the end, also on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import shutil
import signal
import sqlite3
import statistics
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from hallnav.deploy.procs import Child, ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared import keys, paths
from hallnav.shared.errors import CommandError

ZENOH = paths.shipped("deploy/zenoh")
ROBOT = "r1"
FINAL = ("arrived", "canceled", "failed")
MOVING_MODES = ("following", "turning")
DETOUR_FACTOR, DETOUR_SLACK_M = 1.1, 3.0   # driven > 1.1 x planned + 3 m: the mission went another way
SCENARIOS = ("offboard", "router", "camera")


class ChaosError(RuntimeError):
    """A scenario could not go on (a service did not come up, a mission was refused)."""


@dataclass
class Check:
    name: str
    ok: bool
    figures: str

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: {self.figures}"


def host_line() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"host: {platform.platform()} {platform.machine()}, {os.cpu_count()} cores ({model}), "
            f"load {load:.1f}, Python {platform.python_version()}")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(predicate: Callable[[], Any], timeout: float, what: str, alive: Callable[[], None] | None = None,
          poll: float = 0.05) -> Any:
    """Poll ``predicate`` until it is truthy (returned) or ``timeout``; ``alive`` raises for a dead service."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if alive is not None:
            alive()
        if time.monotonic() > deadline:
            raise ChaosError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


def _stats(values: list[float]) -> str:
    if not values:
        return "n/a"
    return f"median {statistics.median(values):.1f} s, max {max(values):.1f} s"


# --- what the operator login sees -----------------------------------------------------------


class Watch:
    """The robot's status, events and mission telemetry and both liveliness tokens, with arrival times.

    Zenoh callbacks only decode and append (under a lock); readers copy.
    """

    def __init__(self, session, robot: str = ROBOT) -> None:
        from hallnav.shared import messages as M

        self.lock = threading.Lock()
        self.status: list[tuple[float, Any]] = []
        self.events: list[tuple[float, Any]] = []
        self.mission: list[tuple[float, dict]] = []
        self.offboard_alive: list[tuple[float, bool]] = []
        self.edge_alive: list[tuple[float, bool]] = []
        self.bad = 0
        self._subs = [
            session.declare_subscriber(keys.status(robot), self._msg(self.status, M.EdgeStatus.unpack)),
            session.declare_subscriber(keys.event(robot), self._msg(self.events, M.Event.unpack)),
            session.declare_subscriber(keys.telemetry(robot, "mission"), self._msg(self.mission, json.loads)),
            session.liveliness().declare_subscriber(keys.OFFBOARD_ALIVE, self._alive(self.offboard_alive),
                                                    history=True),
            session.liveliness().declare_subscriber(keys.edge_alive(robot), self._alive(self.edge_alive),
                                                    history=True),
        ]

    def _msg(self, into: list, decode: Callable[[bytes], Any]):
        from hallnav.shared.session import payload_bytes

        def callback(sample) -> None:
            try:
                value = decode(payload_bytes(sample))
            except ValueError:
                self.bad += 1
                return
            with self.lock:
                into.append((time.monotonic(), value))
        return callback

    def _alive(self, into: list):
        import zenoh

        def callback(sample) -> None:
            with self.lock:
                into.append((time.monotonic(), sample.kind == zenoh.SampleKind.PUT))
        return callback

    def since(self, name: str, t: float = 0.0) -> list[tuple[float, Any]]:
        with self.lock:
            return [(when, v) for when, v in getattr(self, name) if when >= t]

    def alive_now(self, name: str) -> bool:
        with self.lock:
            items = getattr(self, name)
            return bool(items) and items[-1][1]

    def mission_state(self, mission: str) -> str:
        with self.lock:
            for _t, m in reversed(self.mission):
                if m.get("id") == mission:
                    return str(m.get("state"))
        return ""

    def last_status(self):
        with self.lock:
            return self.status[-1][1] if self.status else None

    def undeclare(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the session may be gone already
                pass


# --- one deployment --------------------------------------------------------------------------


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


class Rig:
    """Router, offboard and one edge on the sim as separate processes, and the operator's ``Watch``."""

    def __init__(self, work: Path, args: argparse.Namespace) -> None:
        from hallnav.shared.mapfile import load_map

        self.work = work
        self.args = args
        self.port = _free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.map_path = Path(args.map).resolve()
        self.map = load_map(self.map_path)
        self.db = work / "offboard.db"
        self.procs = ProcessGroup(work / "logs")
        self.router: Child | None = None
        self.offboard: Child | None = None
        self.edge: Child | None = None
        self.starts: Counter[str] = Counter()
        self.killed: list[Child] = []
        self.session: Any = None
        self._watch: Watch | None = None
        self._n_goto = 0
        self._write_configs()

    def _write_configs(self) -> None:
        offboard = yaml.safe_load(paths.shipped("deploy/config/offboard.yaml").read_text())
        offboard["offboard"].update(map=str(self.map_path), db=str(self.db),
                                    zenoh={"config_file": str(ZENOH / "offboard.json5"), "connect": [self.endpoint]})
        edge = yaml.safe_load(paths.shipped("deploy/config/edge.yaml").read_text())
        edge["edge"].update(robot=ROBOT, map=str(self.map_path), perception={"type": "sim_oracle"},
                            zenoh={"config_file": str(ZENOH / "edge.json5"), "connect": [self.endpoint]})
        edge["edge"]["sim"].update(pedestrians=0, furniture=0, seed=self.args.seed,
                                   lockstep=self.args.pace == "lockstep")
        self.offboard_cfg, self.edge_cfg = self.work / "offboard.yaml", self.work / "edge.yaml"
        self.offboard_cfg.write_text(yaml.safe_dump(offboard))
        self.edge_cfg.write_text(yaml.safe_dump(edge))

    @property
    def watch(self) -> Watch:
        if self._watch is None:
            raise ChaosError("the operator's session is not open (Rig.up first)")
        return self._watch

    # processes ------------------------------------------------------------------------------
    def _start(self, name: str, argv: list[str]) -> Child:
        self.starts[name] += 1
        n = self.starts[name]
        return self.procs.start(name if n == 1 else f"{name}-{n}", argv)

    def start_router(self) -> float:
        """Start the router on this rig's port; returns when it accepts connections (monotonic time)."""
        self.router = self._start("router", hallnav_argv("router", "--config", str(ZENOH / "router.json5"),
                                                         "--listen", self.endpoint))
        wait_listening(self.port, self.procs, timeout=60.0)
        return time.monotonic()

    def offboard_argv(self) -> list[str]:
        return hallnav_argv("offboard", "--config", str(self.offboard_cfg), "--db", str(self.db),
                            "--connect", self.endpoint)

    def start_offboard(self) -> float:
        self.offboard = self._start("offboard", self.offboard_argv())
        return time.monotonic()

    def start_edge(self) -> None:
        self.edge = self._start("edge", hallnav_argv("edge", "--config", str(self.edge_cfg),
                                                     "--" + self.args.pace))

    def kill(self, child: Child | None) -> float:
        """SIGKILL the child's whole process group (systemd's KillMode=control-group); time of the kill.

        The dead child leaves the group (whose readiness waits fail on any dead member) for ``killed``.
        """
        if child is None:
            raise ChaosError("nothing to kill: the service was never started")
        t = time.monotonic()
        try:
            os.killpg(child.popen.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        child.popen.wait(timeout=10)
        self.procs.children.remove(child)
        self.killed.append(child)
        return t

    def check_alive(self) -> None:
        try:
            self.procs.check_alive()
        except RuntimeError as exc:
            raise ChaosError(str(exc)) from None

    def up(self) -> None:
        """Router, the operator's session, offboard, edge; returns once the robot is localised."""
        from hallnav.shared.session import SessionConfig, open_session

        self.start_router()
        self.session = open_session(SessionConfig(config_file=str(ZENOH / "operator.json5"),
                                                  connect=[self.endpoint]))
        self._watch = Watch(self.session)
        self.start_offboard()
        _wait(lambda: self.watch.alive_now("offboard_alive"), 90, "the offboard's liveliness", self.check_alive)
        self.start_edge()
        _wait(lambda: self.watch.alive_now("edge_alive"), 120, "the edge's liveliness", self.check_alive)
        _wait(lambda: (s := self.watch.last_status()) is not None and s.hallway is not None, 60,
              "the edge to localise", self.check_alive)

    def down(self) -> dict[str, int]:
        if self._watch is not None:
            self._watch.undeclare()
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
            self.session = None
        codes = self.procs.stop_all()
        return {**{c.name: c.popen.returncode for c in self.killed}, **codes}

    # missions ----------------------------------------------------------------------------------
    def goto(self, dest: str, timeout: float = 60.0) -> str:
        """Send ``goto dest`` as the operator; the mission id. Retries while the service has no robot yet."""
        from hallnav.shared.messages import DecodeError, MissionReply, MissionRequest
        from hallnav.shared.session import payload_bytes

        self._n_goto += 1
        request = MissionRequest(robot=ROBOT, op="goto", dest=dest, id=f"chaos-{self._n_goto}", sender="chaos")
        deadline = time.monotonic() + timeout
        why = "no reply"
        while time.monotonic() < deadline:
            self.check_alive()
            reply = None
            for answer in self.session.get(keys.mission_request(ROBOT), payload=request.pack(), timeout=5.0):
                if answer.ok is not None:
                    try:
                        reply = MissionReply.decode(payload_bytes(answer.ok))
                    except DecodeError as exc:
                        why = str(exc)
            if reply is not None and reply.ok and reply.mission:
                return reply.mission
            if reply is not None:
                why = f"{reply.code}: {reply.reason}"
                if reply.code not in ("robot_offline", "timeout", "refused", "unknown_robot"):
                    break
            time.sleep(1.0)   # the service is busy or has not heard of the robot yet: ask again
        raise ChaosError(f"goto {dest} not accepted: {why}")

    def watch_event(self, kind: str, since: float) -> bool:
        return any(e.kind == kind for _t, e in self.watch.since("events", since))

    def odometry(self) -> float | None:
        status = self._watch.last_status() if self._watch else None
        return None if status is None else status.odometry_m

    def route_m(self, dest: str) -> float:
        from hallnav.shared.route import PlanError, plan_route

        status = self._watch.last_status() if self._watch else None
        start = status.hallway if status is not None and status.hallway else 1
        try:
            return plan_route(self.map, start, dest).length
        except PlanError:
            return math.inf

    def pick_destination(self, rng: random.Random, previous: str | None) -> str:
        """A random place other than the last, preferring routes of at most ``--max-route`` metres."""
        names = [n for n in self.map.places if n != previous]
        lengths = {n: self.route_m(n) for n in names}
        short = [n for n in names if lengths[n] <= self.args.max_route]
        return rng.choice(short) if short else min(names, key=lambda n: lengths[n])

    def stored_events(self) -> tuple[list[tuple], bool]:
        """The offboard's events table, read-only: (rows as (boot, seq, t_ns, kind), has a boot column)."""
        if not self.db.exists():
            return [], False
        conn = sqlite3.connect(f"file:{self.db}?mode=ro", uri=True, timeout=10.0)
        try:
            columns = {row[1] for row in conn.execute("PRAGMA table_info(events)")}
            boot = "boot" if "boot" in columns else "0"
            rows = conn.execute(f"SELECT {boot}, seq, t_ns, kind FROM events WHERE robot = ?", (ROBOT,)).fetchall()
        finally:
            conn.close()
        return rows, "boot" in columns


def event_key(boot: int, seq: int, t_ns: int, kind: str, by_boot: bool) -> tuple:
    """How an event is named: (boot, seq) where the edge numbers its runs and events, else (t_ns, kind)."""
    return ("b", boot, seq) if by_boot and boot and seq else ("t", t_ns, kind)


def compare_events(published: list, stored: list[tuple], db_has_boot: bool) -> dict:
    """Published ``Event``\\ s against stored (boot, seq, t_ns, kind) rows: missing, duplicated, unexpected."""
    by_boot = db_has_boot and bool(published) and all(e.boot and e.seq for e in published)
    pub = Counter(event_key(e.boot, e.seq, e.t_ns, e.kind, by_boot) for e in published)
    rows = Counter(event_key(b or 0, s or 0, t, k, by_boot) for b, s, t, k in stored)
    missing = {k for k in pub if k not in rows}
    kinds = Counter(e.kind for e in published if event_key(e.boot, e.seq, e.t_ns, e.kind, by_boot) in missing)
    gaps = 0
    if by_boot:   # numbers 1..n of a run that nobody stored, seen here or not (the outage's events)
        for boot in {e.boot for e in published}:
            kept = {s for b, s, _t, _k in stored if b == boot and s}
            top = max([e.seq for e in published if e.boot == boot] + list(kept))
            gaps += sum(1 for n in range(1, top + 1) if n not in kept)
    return {"published": sum(pub.values()), "stored": sum(rows.values()), "missing": len(missing), "gaps": gaps,
            "duplicated": sum(n - 1 for n in rows.values() if n > 1),
            "unexpected": sum(1 for k in rows if k not in pub),
            "matched_by": "(boot, seq)" if by_boot else "(t_ns, kind)", "missing_kinds": dict(kinds),
            "published_twice": sum(n - 1 for n in pub.values() if n > 1)}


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


def _events_ok(events: dict) -> bool:
    return events["missing"] == 0 and events["duplicated"] == 0 and events["gaps"] == 0


def _events_line(events: dict) -> str:
    return (f"published {events['published']}, stored {events['stored']}, missing {events['missing']}"
            + (f" {events['missing_kinds']}" if events["missing"] else "")
            + f", duplicated {events['duplicated']}, matched by {events['matched_by']}"
            + (f"; gaps in the edge's numbering {events['gaps']}" if events["matched_by"] == "(boot, seq)" else ""))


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


# --- the command ---------------------------------------------------------------------------------


def _broken(name: str, exc: Exception, say) -> tuple[list[Check], dict]:
    text = str(exc) if isinstance(exc, (ChaosError, RuntimeError)) else f"{type(exc).__name__}: {exc}"
    say(f"{name}: {text}")
    return [Check(f"{name}: scenario ran to its end", False, text.splitlines()[0] if text else "?")], \
        {"error": text}


def _run_process_scenario(name: str, fn, args: argparse.Namespace, base: Path, say) -> tuple[list[Check], dict]:
    work = base / name
    work.mkdir(parents=True, exist_ok=True)
    try:
        rig = Rig(work, args)
    except Exception as exc:
        return _broken(name, exc, say)
    with rig.procs:
        try:
            checks, data = fn(rig, args, say)
        except Exception as exc:   # a chaos run reports what broke, with the logs, rather than crash
            checks, data = _broken(name, exc, say)
        finally:
            codes = rig.down()
    data["exit_codes"] = codes
    data["logs"] = str(work / "logs")
    left = [c.name for c in rig.procs.children if c.alive()]
    if left:
        checks.append(Check(f"{name}: everything stopped", False, f"still running: {', '.join(left)}"))
    return checks, data


def run(args: argparse.Namespace) -> int:
    from hallnav.shared.mapfile import MapError, load_map

    if args.kills < 0:
        raise CommandError(f"--kills must be >= 0, got {args.kills}", 2)
    if args.kills_per_mission < 1:
        raise CommandError(f"--kills-per-mission must be >= 1, got {args.kills_per_mission}", 2)
    if args.stalls < 1:
        raise CommandError(f"--stalls must be >= 1, got {args.stalls}", 2)
    if not 0 < args.kill_after[0] <= args.kill_after[1]:
        raise CommandError(f"--kill-after: expected 0 < MIN <= MAX seconds, got {args.kill_after}", 2)
    try:
        load_map(args.map)
    except MapError as exc:
        raise CommandError(str(exc), 2) from None
    scenarios = SCENARIOS if args.scenario == "all" else (args.scenario,)
    base = Path(args.logs).resolve() if args.logs else Path(tempfile.mkdtemp(prefix="hallnav-chaos-"))
    base.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - t0:6.1f} s] {text}", flush=True)

    host = host_line()
    say(f"hallnav bench chaos: {', '.join(scenarios)}; sim {args.pace}; work folder {base}")
    checks: list[Check] = []
    results: dict[str, Any] = {}
    for name in scenarios:
        t_scenario = time.monotonic()
        say(f"--- {name}")
        if name == "camera":
            try:
                c, data = scenario_camera(args, say)
            except Exception as exc:
                c, data = _broken(name, exc, say)
        else:
            c, data = _run_process_scenario(name, scenario_offboard if name == "offboard" else scenario_router,
                                            args, base, say)
        data["wall_s"] = round(time.monotonic() - t_scenario, 1)
        checks += c
        results[name] = data
    ok = all(c.ok for c in checks)
    print()
    print(host)
    for check in checks:
        print(check.line())
    print(f"{'PASS' if ok else 'FAIL'}: {sum(c.ok for c in checks)}/{len(checks)} checks in "
          f"{time.monotonic() - t0:.0f} s")
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, json.dumps({"ok": ok, "host": host, "args": {k: v for k, v in vars(args).items()
                                                                           if k != "func"},
                                          "checks": [asdict(c) for c in checks], "scenarios": results},
                                         indent=2, default=str))
    if not args.logs and ok:
        shutil.rmtree(base, ignore_errors=True)
    elif not ok:
        print(f"logs and databases kept in {base}")
    return 0 if ok else 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hallnav.shared.mapfile import default_map_path
    from hallnav.shared.messages import EVENT_KINDS as EVENT_CHOICES

    p.add_argument("--scenario", choices=(*SCENARIOS, "all"), default="all", help="what to break (default all)")
    p.add_argument("--kills", type=int, default=20, help="offboard SIGKILLs during missions (default 20)")
    p.add_argument("--kills-per-mission", type=int, default=3, metavar="N",
                   help="each mission gets 1..N of the kills, drawn at random (default 3)")
    p.add_argument("--restart-sec", type=float, default=1.0, metavar="S",
                   help="offboard restarted this long after its death, as systemd's RestartSec (default 1)")
    p.add_argument("--kill-after", type=float, nargs=2, default=(3.0, 12.0), metavar=("MIN", "MAX"),
                   help="each kill comes a random MIN..MAX seconds into a mission's driving (default 3 12)")
    p.add_argument("--kill-on", metavar="EVENT", choices=EVENT_CHOICES,
                   help="kill the offboard right after the edge publishes this event (e.g. intersection, "
                        "turn_start) instead of at a random moment")
    p.add_argument("--outage", type=float, default=5.0, metavar="S",
                   help="router scenario: seconds the router stays down (default 5)")
    p.add_argument("--stalls", type=int, default=5, help="camera scenario: camera stalls mid-route (default 5)")
    p.add_argument("--pace", choices=("realtime", "lockstep"), default="realtime",
                   help="edge sim at wall-clock pace (default) or stepped as fast as the CPU goes")
    p.add_argument("--max-route", type=float, default=40.0, metavar="M",
                   help="prefer destinations at most this many metres away (default 40: 30-60 s at cruise)")
    p.add_argument("--mission-timeout", type=float, default=300.0, metavar="S",
                   help="a mission that has not ended this long after it was sent fails (default 300)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="offboard scenario: stop sending missions after this many seconds (default 3600)")
    p.add_argument("--map", default=str(default_map_path()), help="map file (default: the shipped default map)")
    p.add_argument("--seed", type=int, default=0, help="kill moments, destinations, sim seed (default 0)")
    p.add_argument("--logs", metavar="DIR", help="keep configs, service logs and databases here "
                                                 "(default: a temp folder, removed when every check passes)")
    p.add_argument("--json", metavar="FILE", help="write the checks and every figure as JSON")

