"""`hallnav demo`: the whole system on this machine, on the simulated building.

Usage:
    hallnav demo                                  # one robot, two destinations, lockstep sim
    hallnav demo --robots 2 --dest library --dest lab
    hallnav demo --map my-building.yaml --realtime --logs demo-logs/

It starts, as separate processes on loopback: a Zenoh router, the offboard
mission service and one edge per robot (sim camera, sim body, the shipped
network). Then it sends each robot its destinations one after another, as an
operator would, prints live progress (hallway, mission state, safety events)
and ends with a summary per robot: arrived or not, time, distance driven,
safety stops and collisions. Every process it started is stopped, also on
Ctrl-C. Exit status 0 only when every mission arrived without a collision.

By default four pedestrians walk the building and six tables and chairs
stand along its hallways, so the edge's safety stops show; --pedestrians 0
--furniture 0 drives an empty building. With the shipped network the closed
loop arrived on 20 of 20 random routes with no collision (README, "The edge").

Lockstep (the default) steps the simulated world by a fixed time per camera
frame, so a run does not depend on how fast this machine infers; --realtime
runs the world at wall-clock pace instead.
"""

from __future__ import annotations

import argparse
import copy
import json
import queue
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from hallnav.deploy.procs import ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared import keys, paths
from hallnav.shared.errors import CommandError
from hallnav.shared.localhost import free_port

EDGE_TEMPLATE = paths.shipped("deploy/config/edge.yaml")
DEFAULT_DESTINATIONS = ("library", "lab")
FINAL_STATES = ("arrived", "canceled", "failed")


@dataclass
class Leg:
    dest: str
    mission: str | None = None
    state: str = "requested"
    started: float = 0.0
    ended: float | None = None
    odometry_start: float | None = None
    odometry_end: float | None = None
    stops: int = 0
    collisions: int = 0
    reason: str = ""


@dataclass
class RobotRun:
    name: str
    destinations: list[str]
    legs: list[Leg] = field(default_factory=list)
    hallway: int | None = None
    odometry: float = 0.0
    safety: str = "?"

    @property
    def current(self) -> Leg | None:
        return self.legs[-1] if self.legs and self.legs[-1].ended is None else None




def _write_configs(work: Path, args: argparse.Namespace, port: int, robots: list[str]) -> dict[str, Path]:
    from hallnav.shared.mapfile import load_map

    endpoint = f"tcp/127.0.0.1:{port}"
    map_path = Path(args.map).resolve()
    m = load_map(map_path)
    paths = {"router": work / "router.json5", "offboard": work / "offboard.yaml"}
    paths["router"].write_text(json.dumps({
        "mode": "router", "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
    }, indent=2))
    client = {"mode": "client", "connect": [endpoint]}
    paths["offboard"].write_text(yaml.safe_dump({"offboard": {
        "map": str(map_path), "robots": robots, "db": str(work / "offboard.db"), "zenoh": client}}))
    template = yaml.safe_load(EDGE_TEMPLATE.read_text())["edge"]
    starts = _start_hallways(m, len(robots))
    for k, robot in enumerate(robots):
        cfg = copy.deepcopy(template)
        cfg.update(robot=robot, map=str(map_path), zenoh=client)
        cfg["sim"].update(seed=args.seed + k, start=[starts[k], 0.15], lockstep=not args.realtime,
                          pedestrians=args.pedestrians, furniture=args.furniture)
        if args.oracle:
            cfg["perception"] = {"type": "sim_oracle"}
        else:
            cfg["perception"]["model"] = str(Path(args.model).resolve())
        paths[robot] = work / f"edge-{robot}.yaml"
        paths[robot].write_text(yaml.safe_dump({"edge": cfg}))
    return paths


def _start_hallways(m, n: int) -> list[int]:
    """Different start hallways for the robots, spread over the map (the first is 1 on the default)."""
    ids = sorted(m.directed)
    return [ids[(k * 7) % len(ids)] for k in range(n)]


class Demo:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.robots = [RobotRun(f"r{k + 1}", list(args.dest or DEFAULT_DESTINATIONS)) for k in range(args.robots)]
        self.by_name = {r.name: r for r in self.robots}
        self.inbox: queue.Queue = queue.Queue()
        self.t0 = time.monotonic()

    def say(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f} s] {text}", flush=True)

    # Zenoh callbacks only hand off -------------------------------------------
    def _on_sample(self, kind: str):
        from hallnav.shared.session import payload_bytes

        def callback(sample) -> None:
            self.inbox.put((kind, str(sample.key_expr), payload_bytes(sample)))
        return callback

    def run(self) -> int:
        from hallnav.shared.session import SessionConfig, open_session

        work = Path(self.args.logs).resolve() if self.args.logs else Path(tempfile.mkdtemp(prefix="hallnav-demo-"))
        work.mkdir(parents=True, exist_ok=True)
        port = free_port()
        paths = _write_configs(work, self.args, port, [r.name for r in self.robots])
        self.say(f"hallnav demo: {len(self.robots)} robot(s) on {Path(self.args.map).name}, "
                 f"{'real-time' if self.args.realtime else 'lockstep'} sim; logs in {work}")
        with ProcessGroup(work) as procs:
            procs.start("router", hallnav_argv("router", "--config", str(paths["router"])))
            wait_listening(port, procs)
            procs.start("offboard", hallnav_argv("offboard", "--config", str(paths["offboard"])))
            for robot in self.robots:
                procs.start(f"edge-{robot.name}", hallnav_argv("edge", "--config", str(paths[robot.name]), "--quiet"))
            session = open_session(SessionConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
            try:
                subs = [session.declare_subscriber(keys.ANY_EVENT, self._on_sample("event")),
                        session.declare_subscriber(keys.ANY_STATUS, self._on_sample("status")),
                        session.declare_subscriber(keys.ANY_TELEMETRY, self._on_sample("telemetry"))]
                self._wait_ready(session, procs)
                ok = self._drive(session, procs)
                for sub in subs:
                    sub.undeclare()
            finally:
                session.close()
            codes = procs.stop_all()
        self._summary()
        bad = {name: code for name, code in codes.items() if code not in (0, -15, 143)}
        if bad:
            print(f"warning: processes exited uncleanly: {bad}; logs in {work}", file=sys.stderr)
        return 0 if ok else 1

    def _wait_ready(self, session, procs: ProcessGroup) -> None:
        deadline = time.monotonic() + self.args.startup_timeout
        waiting = {r.name for r in self.robots}
        offboard = False
        self.say("waiting for the offboard and the edge(s) (loading the network) ...")
        while waiting or not offboard:
            procs.check_alive()
            if time.monotonic() > deadline:
                raise CommandError(f"not ready after {self.args.startup_timeout:.0f} s: waiting for "
                                   f"{', '.join(sorted(waiting)) or 'the offboard'}; see logs in {procs.log_dir}", 6)
            alive = {str(r.ok.key_expr) for r in session.liveliness().get("hallnav/**", timeout=1.0) if r.ok}
            offboard = keys.OFFBOARD_ALIVE in alive
            waiting = {name for name in waiting if keys.edge_alive(name) not in alive}
            if waiting or not offboard:
                time.sleep(0.5)
        self.say("all up: " + ", ".join(r.name for r in self.robots) + " and the offboard")

    def _goto(self, session, robot: RobotRun) -> None:
        from hallnav.shared.messages import DecodeError, MissionReply, MissionRequest

        dest = robot.destinations[len(robot.legs)]
        leg = Leg(dest, started=time.monotonic(), odometry_start=robot.odometry)
        robot.legs.append(leg)
        request = MissionRequest(robot=robot.name, op="goto", dest=dest, id=f"demo-{robot.name}-{len(robot.legs)}",
                                 sender="demo")
        reply = None
        for _attempt in range(20):  # the offboard learns the robot's hallway from its first predictions
            for answer in session.get(keys.mission_request(robot.name), payload=request.pack(), timeout=5.0):
                if answer.ok:
                    try:
                        reply = MissionReply.decode(answer.ok.payload.to_bytes())
                    except DecodeError as exc:
                        leg.reason = str(exc)
            if reply is not None and (reply.ok or reply.code not in ("robot_offline", "timeout", "refused")):
                break
            time.sleep(1.0)
        if reply is None or not reply.ok:
            leg.state, leg.ended = "failed", time.monotonic()
            leg.reason = reply.reason if reply else "no reply from the mission service"
            self.say(f"{robot.name}: goto {dest} refused: {leg.reason}")
            return
        leg.mission, leg.state = reply.mission, reply.state or "dispatched"
        route = " ".join(f"{s.hallway}{'' if s.turn == 'none' else '-' + s.turn[0].upper()}" for s in reply.steps)
        self.say(f"{robot.name}: goto {dest} -> mission {leg.mission}, route {route}")

    def _drive(self, session, procs: ProcessGroup) -> bool:
        for robot in self.robots:
            self._goto(session, robot)
        deadline = time.monotonic() + self.args.timeout
        while any(r.current or len(r.legs) < len(r.destinations) for r in self.robots):
            if time.monotonic() > deadline:
                for robot in self.robots:
                    if robot.current:
                        robot.current.state, robot.current.ended = "timed out", time.monotonic()
                self.say(f"time-out after {self.args.timeout:.0f} s")
                break
            procs.check_alive()
            try:
                kind, key, payload = self.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            self._handle(kind, key, payload)
            for robot in self.robots:
                if robot.current is None and len(robot.legs) < len(robot.destinations):
                    self._goto(session, robot)
        return all(leg.state == "arrived" and leg.collisions == 0 for r in self.robots for leg in r.legs) \
            and all(len(r.legs) == len(r.destinations) for r in self.robots)

    def _handle(self, kind: str, key: str, payload: bytes) -> None:
        from hallnav.shared.messages import DecodeError, EdgeStatus, Event

        try:
            robot = self.by_name.get(keys.robot_of(key))
        except ValueError:
            return
        if robot is None:
            return
        leg = robot.current
        try:
            if kind == "status":
                status = EdgeStatus.unpack(payload)
                robot.odometry = status.odometry_m
                if status.hallway != robot.hallway and status.hallway is not None:
                    robot.hallway = status.hallway
                    self.say(f"{robot.name}: in hallway {status.hallway} ({status.mode}, "
                             f"{status.frame_hz:.1f} frames/s, inference {status.infer_ms:.0f} ms)")
                if status.safety != robot.safety:
                    # Slow-downs come and go with every pedestrian; stops are worth a line.
                    if status.safety in ("stop", "estop") or robot.safety in ("stop", "estop"):
                        self.say(f"{robot.name}: safety {status.safety}"
                                 + (f": {status.safety_reason}" if status.safety_reason else ""))
                    robot.safety = status.safety
            elif kind == "event":
                event = Event.unpack(payload)
                if event.kind in ("safety_stop", "collision", "estop", "fault", "link_lost", "off_route",
                                  "turn_start", "turn_done", "arrived", "intersection"):
                    self.say(f"{robot.name}: {event.kind.replace('_', ' ')}"
                             + (f" (hallway {event.hallway})" if event.hallway else "")
                             + (f": {event.detail}" if event.detail else ""))
                if leg is not None:
                    leg.stops += event.kind == "safety_stop"
                    leg.collisions += event.kind == "collision"
            elif kind == "telemetry" and key == keys.telemetry(robot.name, "mission") and leg is not None:
                mission = json.loads(payload)
                if mission.get("id") != leg.mission:
                    return
                state = mission.get("state", leg.state)
                if state != leg.state:
                    leg.state = state
                    self.say(f"{robot.name}: mission {leg.mission} {state}"
                             + (f" ({mission['reason']})" if mission.get("reason") else ""))
                if state in FINAL_STATES:
                    leg.ended, leg.odometry_end = time.monotonic(), robot.odometry
                    leg.reason = mission.get("reason", "")
        except (DecodeError, ValueError):
            return

    def _summary(self) -> None:
        print("\nsummary (wall s: wall-clock seconds from the request to the mission's end)")
        print(f"  {'robot':6} {'destination':14} {'result':10} {'wall s':>7} {'dist m':>7} {'stops':>5} "
              f"{'collisions':>10}")
        for robot in self.robots:
            for leg in robot.legs:
                took = (leg.ended or time.monotonic()) - leg.started
                end = leg.odometry_end if leg.odometry_end is not None else robot.odometry
                dist = end - (leg.odometry_start or 0.0)
                print(f"  {robot.name:6} {leg.dest:14} {leg.state:10} {took:7.1f} {dist:7.1f} {leg.stops:5d} "
                      f"{leg.collisions:10d}" + (f"  {leg.reason}" if leg.reason and leg.state != "arrived" else ""))
            for dest in robot.destinations[len(robot.legs):]:
                print(f"  {robot.name:6} {dest:14} {'not sent':10}")


def run(args: argparse.Namespace) -> int:
    from hallnav.shared.mapfile import MapError, load_map

    if args.robots < 1 or args.robots > 8:
        raise CommandError(f"--robots must be 1..8 on one machine, got {args.robots}", 2)
    try:
        m = load_map(args.map)
        for dest in args.dest or DEFAULT_DESTINATIONS:
            m.resolve(dest)
    except MapError as exc:
        raise CommandError(str(exc), 3) from None
    if not args.oracle:
        args.model = str(robot_model(Path(args.model) if args.model else None))
    return Demo(args).run()


def robot_model(model: Path | None) -> Path:
    """The exported model the edges run: ``model`` (.onnx as is, a .pt exported once and cached),
    by default the shipped models/default.onnx, exported from models/default.pt when it is missing."""
    from hallnav.shared.modelfile import ModelError
    from hallnav.training.checkpoint import exported

    shipped_onnx, shipped_pt = paths.shipped("models/default.onnx"), paths.shipped("models/default.pt")
    if model is None:
        if shipped_onnx.is_file() and not (shipped_pt.is_file() and
                                           shipped_pt.stat().st_mtime > shipped_onnx.stat().st_mtime):
            return shipped_onnx
        model = shipped_pt
    if not model.exists():
        raise CommandError(f"no model at {model}: pass --model FILE (trained for this map)", 1)
    if model.suffix == ".onnx":
        return model.resolve()
    try:
        return exported(model)
    except ModelError as exc:
        raise CommandError(str(exc), 2) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hallnav.shared.mapfile import default_map_path

    p.add_argument("--map", default=str(default_map_path()), help="map file (default: the shipped default map)")
    p.add_argument("--robots", type=int, default=1, help="robots driving at once, r1..rN (default 1)")
    p.add_argument("--dest", action="append", metavar="DEST",
                   help="a destination (hallway ID or place), repeat for several, visited in order "
                        f"(default: {' then '.join(DEFAULT_DESTINATIONS)})")
    p.add_argument("--realtime", action="store_true", help="run the simulated world at wall-clock pace")
    p.add_argument("--pedestrians", type=int, default=4, help="pedestrians walking the map (default 4)")
    p.add_argument("--furniture", type=int, default=6,
                   help="tables and chairs along the hallways (default 6; 0 and --pedestrians 0: an empty building)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--model", help="perception model, .onnx or a .pt checkpoint (default: models/default.onnx)")
    p.add_argument("--oracle", action="store_true",
                   help="perceive with the simulator's ground-truth labels instead of the network "
                        "(tests the plumbing without a model; not a navigation result)")
    p.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds (default 600)")
    p.add_argument("--startup-timeout", type=float, default=180.0,
                   help="seconds to wait for the services (default 180)")
    p.add_argument("--logs", metavar="DIR", help="keep configs and service logs here (default: a temp folder)")
