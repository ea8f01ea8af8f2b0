"""Every Zenoh call of the dashboard: the read-only telemetry session and the operators' sessions.

``TelemetryLink`` logs in as the ``dashboard`` role (deploy/zenoh/dashboard.json5):
it subscribes ``hallnav/*/telemetry/**`` and ``hallnav/fleet/telemetry`` (the
router's ACL matches these declared expressions; ``hallnav/**`` would receive
nothing), asks the offboard's queryables for the latest values and for
``hallnav/map``, and hands every sample to the ``Hub``. Its callbacks only hand
off: the hub stores the value under a lock and returns.

``OperatorLink`` is a second session, opened with the user and password an
operator typed into the page: the router's access control decides what it may
do, not the page or this server. It performs the ``Action``s of actions.py as
the operator CLI does (hallnav/offboard/operator.py).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import replace
from typing import Any

import zenoh

from hallnav.dashboard.actions import Action, ack_json, edge_command, mission_request, reply_json
from hallnav.dashboard.hub import Hub
from hallnav.shared import keys
from hallnav.shared.messages import Ack, DecodeError, MissionReply
from hallnav.shared.session import BYTES, SessionConfig, open_session, payload_bytes

log = logging.getLogger(__name__)


class TelemetryLink:
    """The dashboard's own session: telemetry and the map into the hub."""

    def __init__(self, cfg: SessionConfig, hub: Hub, map_retry_s: float = 2.0):
        self.cfg = cfg
        self.hub = hub
        self.map_retry_s = map_retry_s
        self.session: zenoh.Session | None = None
        self._subscribers: list[Any] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.map_hash: str | None = None      # the fleet line's map hash when the map was fetched

    def open(self) -> None:
        """Open the session (RuntimeError with one line on failure) and start receiving."""
        self.session = open_session(self.cfg)
        hub = self.hub

        def hand_off(sample: zenoh.Sample) -> None:
            hub.put_payload(str(sample.key_expr), payload_bytes(sample))

        for key in (keys.ANY_TELEMETRY, keys.FLEET_TELEMETRY):
            self._subscribers.append(self.session.declare_subscriber(key, hand_off))
        self._thread = threading.Thread(target=self._fetch_loop, name="dashboard-fetch", daemon=True)
        self._thread.start()

    def _fetch_loop(self) -> None:
        """The latest telemetry once, then the map: until it comes, and again when the fleet's map changes."""
        self.fetch_latest()
        while not self._stop.is_set():
            fleet = self.hub.get("fleet") or {}
            wanted = fleet.get("map")
            if self.hub.get("map") is None:
                if self.fetch_map():
                    self.map_hash = wanted
            elif wanted and wanted != self.map_hash:
                if self.map_hash is None:
                    self.map_hash = wanted     # the first fleet line since the map came: the map in use
                elif self.fetch_map():         # the service plans on another map now
                    self.map_hash = wanted
            self._stop.wait(self.map_retry_s)

    def _opened(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError("the dashboard's telemetry session is not open (call open first)")
        return self.session

    def fetch_latest(self, timeout: float = 2.0) -> int:
        """The offboard's latest value of every telemetry key (so a new page fills at once)."""
        session = self._opened()
        got = 0
        try:
            for key in (keys.ANY_TELEMETRY, keys.FLEET_TELEMETRY):
                for answer in session.get(key, timeout=timeout):
                    if answer.ok is not None and self.hub.put_payload(str(answer.ok.key_expr),
                                                                      payload_bytes(answer.ok)):
                        got += 1
        except zenoh.ZError as exc:
            log.warning("latest telemetry: %s", exc)
        return got

    def fetch_map(self, timeout: float = 2.0) -> bool:
        session = self._opened()
        try:
            for answer in session.get(keys.MAP, timeout=timeout):
                if answer.ok is not None and self.hub.put_payload(keys.MAP, payload_bytes(answer.ok)):
                    log.info("map received from %s", keys.MAP)
                    return True
        except zenoh.ZError as exc:
            log.warning("map: %s", exc)
        return False

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for subscriber in self._subscribers:
            try:
                subscriber.undeclare()
            except zenoh.ZError:
                pass
        if self.session is not None:
            self.session.close()


class OperatorLink:
    """A session logged in with an operator's credentials, and the actions it performs."""

    def __init__(self, cfg: SessionConfig, user: str, password: str, timeout: float = 5.0):
        self.cfg = replace(cfg, user=user, password=password)
        self.user = user
        self.timeout = timeout
        self.session: zenoh.Session | None = None

    def open(self) -> None:
        """RuntimeError with the router's refusal in one line if the login is not accepted."""
        self.session = open_session(self.cfg)

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    @property
    def sender(self) -> str:
        return f"dashboard:{self.user}"

    @staticmethod
    def _alive(session: zenoh.Session, key: str) -> bool:
        try:
            return any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))
        except zenoh.ZError:
            return False

    def _mission(self, session: zenoh.Session, action: Action, timeout: float) -> tuple[int, dict]:
        request = mission_request(action, self.sender)
        problem = ""
        for answer in session.get(keys.mission_request(action.robot), payload=request.pack(),
                                       encoding=BYTES, timeout=timeout):
            if answer.ok is None:
                problem = payload_bytes(answer.err).decode("utf-8", "replace")[:200]
                continue
            try:
                return 200, reply_json(MissionReply.decode(payload_bytes(answer.ok)))
            except DecodeError as exc:
                problem = f"bad reply from the mission service: {exc}"
        if not self._alive(session, keys.OFFBOARD_ALIVE):
            return 503, {"ok": False, "code": "offboard_unreachable",
                         "reason": f"no mission service is up ({keys.OFFBOARD_ALIVE} absent), "
                                   "or this login may not see it"}
        return 504, {"ok": False, "code": "timeout",
                     "reason": f"the mission service did not answer {action.action} within {timeout:g} s"
                               + (f" ({problem})" if problem else "")
                               + "; is this login allowed to command robots?"}

    def _edge(self, session: zenoh.Session, robot: str, kind: str, timeout: float) -> tuple[int, dict]:
        command = edge_command(robot, kind, self.sender)
        for answer in session.get(keys.cmd(robot), payload=command.pack(), encoding=BYTES,
                                       timeout=timeout):
            if answer.ok is None:
                continue
            try:
                return 200, ack_json(Ack.unpack(payload_bytes(answer.ok)))
            except DecodeError:
                continue
        if not self._alive(session, keys.edge_alive(robot)):
            return 503, {"ok": False, "code": "robot_offline",
                         "reason": f"robot {robot} has no liveliness token ({keys.edge_alive(robot)})"}
        return 504, {"ok": False, "code": "timeout",
                     "reason": f"robot {robot} did not acknowledge {kind} within {timeout:g} s"}

    def perform(self, action: Action) -> tuple[int, dict]:
        """(HTTP status, the reply the page shows). Blocking: call it off the event loop."""
        session = self.session   # one reference throughout: close() may set the attribute to None meanwhile
        if session is None:
            return 403, {"ok": False, "code": "not_logged_in", "reason": "the operator session is closed"}
        try:
            if action.action == "estop":
                # The edge first: it is what stops the robot, and it needs no offboard (as hallnav estop does).
                status, body = self._edge(session, action.robot, "estop", self.timeout)
                _, service = self._mission(session, action, min(self.timeout, 2.0))
                body["service"] = service
                return status, body
            status, body = self._mission(session, action, self.timeout)
            if action.action == "reset" and body.get("code") == "offboard_unreachable":
                # A latched e-stop must be clearable while the service is down: straight to the edge.
                status, edge = self._edge(session, action.robot, "reset", self.timeout)
                edge["service"] = body
                return status, edge
            return status, body
        except zenoh.ZError as exc:
            return 502, {"ok": False, "code": "error", "reason": f"zenoh: {str(exc).splitlines()[0][:200]}"}
