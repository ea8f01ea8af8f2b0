"""The process rig of `hallnav bench chaos`: router, offboard and one sim edge as OS processes, watched as the operator.

``Rig`` writes the configs (the shipped offboard.yaml and edge.yaml pointed at
a free loopback port and the work folder), starts, SIGKILLs and restarts the
services, sends missions and reads the offboard's event log; ``Watch`` keeps
what the operator login sees (status, events, mission telemetry, liveliness).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import sqlite3
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from hallnav.deploy.procs import Child, ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared import keys, paths
from hallnav.shared.localhost import free_port

ZENOH = paths.shipped("deploy/zenoh")
ROBOT = "r1"
FINAL = ("arrived", "canceled", "failed")
MOVING_MODES = ("following", "turning")


class ChaosError(RuntimeError):
    """A scenario could not go on (a service did not come up, a mission was refused)."""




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


class Rig:
    """Router, offboard and one edge on the sim as separate processes, and the operator's ``Watch``."""

    def __init__(self, work: Path, args: argparse.Namespace) -> None:
        from hallnav.shared.mapfile import load_map

        self.work = work
        self.args = args
        self.port = free_port()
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
