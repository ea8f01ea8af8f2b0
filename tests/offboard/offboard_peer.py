"""Test helpers: a scripted robot peer and a mission service running on loopback.

``ScriptedRobot`` is a real Zenoh session that plays the edge's side of the
protocol: it declares the ``edge/cmd`` queryable and the ``edge/alive``
liveliness token, acknowledges commands (or refuses the kinds it is told to),
records every command, and publishes predictions, status and events -- a
stream at 20 Hz / 5 Hz of its current ``hallway`` when ``stream()`` runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hallnav.shared import keys
from hallnav.shared.messages import Ack, Command, EdgeStatus, Event, Prediction
from hallnav.shared.session import SessionConfig, declare_publisher, open_session, payload_bytes

REPO = Path(__file__).resolve().parents[2]




def wait_until(predicate: Callable[[], Any], timeout: float = 5.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


class ScriptedRobot:
    def __init__(self, name: str, port: int, map_hash: str, hallway: int | None = 1):
        self.name = name
        self.map_hash = map_hash
        self.session = open_session(SessionConfig.loopback(port, mode="client"))
        self.commands: list[Command] = []
        self.refuse: dict[str, str] = {}  # command kind -> reason
        self.silent = False  # do not answer commands at all
        self.hallway = hallway
        self.conf = 0.95
        self.mode = "idle"
        self.mission: str | None = None
        self.route_step: int | None = None
        self.speed = 0.5  # m/s while following: its odometry grows by this (0: blocked, turning in place)
        self.odometry_m = 0.0
        self.seq = 0
        self.event_seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pred = declare_publisher(self.session, keys.prediction(name), "latest")
        self._status = declare_publisher(self.session, keys.status(name), "reliable")
        self._event = declare_publisher(self.session, keys.event(name), "event")
        self._queryable = self.session.declare_queryable(keys.cmd(name), self._on_cmd)
        self._token = None
        self.online()

    # the edge's cmd queryable --------------------------------------------------
    def _on_cmd(self, query: Any) -> None:
        try:
            command = Command.unpack(payload_bytes(query))
        except Exception:  # a test peer just ignores garbage
            return
        with self._lock:
            self.commands.append(command)
        if self.silent:
            return
        reason = self.refuse.get(command.kind)
        if reason is None:
            if command.kind == "route":
                self.mission, self.route_step, self.mode = command.mission, 0, "following"
            elif command.kind in ("pause", "stop"):
                self.mode = "stopped"
            elif command.kind == "resume":
                self.mode = "following"
            elif command.kind == "cancel":
                self.mission, self.route_step, self.mode = None, None, "idle"
            elif command.kind == "estop":
                self.mode = "estop"
        ack = Ack(robot=self.name, id=command.id, accepted=reason is None, reason=reason or "", mode=self.mode)
        query.reply(keys.cmd(self.name), ack.pack())

    def commands_of(self, kind: str) -> list[Command]:
        with self._lock:
            return [c for c in self.commands if c.kind == kind]

    def wait_command(self, kind: str, count: int = 1, timeout: float = 5.0) -> Command:
        return wait_until(lambda: len(self.commands_of(kind)) >= count and self.commands_of(kind)[count - 1],
                          timeout, f"{count} {kind} command(s) at {self.name}")

    # liveliness -----------------------------------------------------------------
    def online(self) -> None:
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.edge_alive(self.name))

    def offline(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    # publishing ---------------------------------------------------------------------
    def predict(self, hallway: int | None = None, conf: float | None = None, t_capture_ns: int | None = None) -> None:
        hallway = self.hallway if hallway is None else hallway
        self.seq += 1
        p = Prediction(robot=self.name, seq=self.seq, t_capture_ns=t_capture_ns or time.time_ns(),
                       hallway=hallway or 0, hallway_conf=self.conf if conf is None else conf,
                       hallway_filtered=hallway, driveable=bytes(64), intersection=0.1, goal=(0.5, 0.4),
                       infer_ms=20.0, model="m0", map=self.map_hash)
        self._pred.put(p.pack())

    def publish_status(self) -> None:
        st = EdgeStatus(robot=self.name, t_ns=time.time_ns(), mode=self.mode, safety="ok", safety_reason="",
                        v_cmd=self.speed if self.mode == "following" else 0.0, w_cmd=0.0, mission=self.mission,
                        route_step=self.route_step, hallway=self.hallway, frame_hz=20.0, infer_ms=20.0,
                        e2e_ms=45.0, drops=0, map=self.map_hash, model="m0", odometry_m=self.odometry_m)
        self._status.put(st.pack())

    def event(self, kind: str, **fields: Any) -> None:
        self.event_seq += 1
        fields.setdefault("mission", self.mission)
        self._event.put(Event(robot=self.name, t_ns=time.time_ns(), kind=kind, seq=self.event_seq, **fields).pack())

    def stream(self, hz: float = 20.0) -> None:
        """Publish predictions of ``self.hallway`` at ``hz`` and status at 5 Hz, until close()."""
        def loop() -> None:
            n = 0
            while not self._stop.wait(1.0 / hz):
                if self.mode == "following":
                    self.odometry_m += self.speed / hz
                if self.hallway is not None:
                    self.predict()
                if n % max(1, int(hz / 5)) == 0:
                    self.publish_status()
                n += 1
        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.session.close()


def get_json(session: Any, key: str, timeout: float = 3.0) -> dict[str, dict]:
    """{key: JSON value} of every reply to a query."""
    out = {}
    for reply in session.get(key, timeout=timeout):
        if reply.ok is not None:
            out[str(reply.ok.key_expr)] = json.loads(payload_bytes(reply.ok))
    return out


def telemetry(session: Any, robot: str, kind: str) -> dict | None:
    return get_json(session, keys.telemetry(robot, kind)).get(keys.telemetry(robot, kind))


def write_config(tmp_path: Path, map_path: Path, port: int, **overrides: Any) -> Path:
    """An offboard.yaml for a service that connects to the hub on ``port``."""
    import yaml
    cfg = {"map": str(map_path), "robots": "any", "db": str(tmp_path / "offboard.db"),
           "zenoh": {"mode": "client", "connect": [f"tcp/127.0.0.1:{port}"]},
           "dispatch_timeout_s": 1.0, "resume_wait_s": 0.3,
           "replan": {"confidence": 0.8, "persistence": 5, "cooldown_s": 0.5}}
    cfg.update(overrides)
    path = tmp_path / "offboard.yaml"
    path.write_text(yaml.safe_dump({"offboard": cfg}))
    return path


def hallnav(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    """Run the hallnav CLI as a real subprocess."""
    return subprocess.run([sys.executable, "-m", "hallnav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def start_service_process(config: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hallnav.cli", "offboard", "--config", str(config),
                             "--log-level", "warning"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def wait_alive(service: Any, robot_name: str, hallway: bool = True) -> None:
    """Until the in-process service sees the robot's token (and a localisation)."""
    wait_until(lambda: robot_name in service.robots and service.robots[robot_name].alive
               and (not hallway or service.robots[robot_name].hallway is not None), 5.0, f"{robot_name} alive")


def request(session: Any, robot: str, op: str, as_json: bool = False, timeout: float = 5.0, **fields: Any):
    """Send a MissionRequest like the CLI does; the decoded MissionReply."""
    from hallnav.shared.messages import MissionReply, MissionRequest
    req = MissionRequest(robot=robot, op=op, **fields)
    payload = req.to_json().encode() if as_json else req.pack()
    for reply in session.get(keys.mission_request(robot), payload=payload, timeout=timeout):
        if reply.ok is not None:
            raw = payload_bytes(reply.ok)
            assert (raw[:1] == b"{") == as_json, "reply format must follow the request's"
            return MissionReply.decode(raw)
    raise AssertionError(f"no reply to {op} for {robot}")
