"""The mission service's Zenoh adapter: plans, dispatches and tracks robots' missions.

Run it with ``hallnav offboard --config deploy/config/offboard.yaml``.

The rules are pure and live in ``mission`` (the state machine) and ``requests``
(operator requests): they take the clock and return what to do. This module
owns the session and every declare/put/get/reply, the loop, the watchdog.

Threads. Zenoh callbacks only decode (a ``DecodeError`` is counted per robot
and per key, logged, never raised) and hand off to one queue; edge events go
through the SQLite writer first (``store.Store.add_event``), so an event is on
disk before the service acts on it. ``run``'s loop thread feeds each item and
the clock to the core, carries out the effects it returns, and kicks the
systemd watchdog every iteration. Commands to the edge are asynchronous
``get``s whose Ack comes back through the queue: one slow robot never stalls
the others.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from hallnav.offboard import requests
from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.mission import TELEMETRY_KINDS, Effect, Missions, Now, Publish, PublishFleet, Reply, Request, Send
from hallnav.offboard.store import Store
from hallnav.shared import keys, systemd
from hallnav.shared.mapfile import Map, load_map
from hallnav.shared.messages import Ack, Command, DecodeError, EdgeStatus, Event, MissionRequest, Prediction
from hallnav.shared.session import BYTES, JSON, declare_publisher, open_session, payload_bytes

log = logging.getLogger(__name__)

OPEN_RETRY_S = 2.0  # Zenoh session could not open: try again after this
CLOSE_TIMEOUT_S = 8.0  # on stop: the most a Zenoh close may take before we exit anyway


def _now() -> Now:
    return Now(time.monotonic(), time.time())


class MissionService:
    """One service for many robots; ``start`` opens Zenoh, ``run`` loops, ``close`` ends."""

    def __init__(self, cfg: OffboardConfig, map_: Map | None = None):
        self.cfg = cfg
        self.map = map_ if map_ is not None else load_map(cfg.map)
        # queue.Queue, not SimpleQueue: on CPython 3.11 a signal that lands in SimpleQueue.get(timeout)
        # can leave it waiting forever, and this loop waits in get() on the main thread, where SIGTERM
        # arrives (measured: the stop hung in 2 of 8 end-to-end runs, and a signal storm hangs it at once).
        self.queue: queue.Queue = queue.Queue()
        self.store = Store(cfg.db, forward=lambda event: self.queue.put(("event", event)))
        self.core = Missions(cfg, self.map, self.store, _now())
        self.internal_errors = 0
        self.session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._publishers: dict[tuple[str, str], Any] = {}
        self._fleet_pub: zenoh.Publisher | None = None

    @property
    def robots(self) -> dict:
        """Every robot's state (``mission.RobotState``), by name; the loop thread's to change."""
        return self.core.robots

    # --- Zenoh ---------------------------------------------------------------
    def start(self) -> None:
        s = self.session = open_session(self.cfg.zenoh)
        self._declared += [
            s.declare_subscriber(keys.ANY_PREDICTION, self._cb_message(Prediction, "prediction")),
            s.declare_subscriber(keys.ANY_STATUS, self._cb_message(EdgeStatus, "status")),
            s.declare_subscriber(keys.ANY_EVENT, self._cb_message(Event, "event")),
            s.declare_queryable(keys.ANY_MISSION_REQUEST, self._cb_request),
            s.declare_queryable(keys.ANY_TELEMETRY, lambda q: self.queue.put(("telemetry_query", q))),
            s.declare_queryable(keys.MAP, lambda q: self.queue.put(("map_query", q))),
            s.liveliness().declare_subscriber(keys.ANY_EDGE_ALIVE, self._cb_alive, history=True),
        ]
        self._fleet_pub = fleet_pub = declare_publisher(s, keys.FLEET_TELEMETRY, "json")
        self._declared.append(fleet_pub)
        self._declared.append(s.liveliness().declare_token(keys.OFFBOARD_ALIVE))
        log.info("mission service up: map %s (%s), %d closed hallways, db %s", self.map.name, self.core.map_hash,
                 len(self.core.closed), self.store.path)

    def close(self) -> None:
        """Commit what the store holds, then leave Zenoh. The run loop has stopped, so
        nothing writes after the store closes; the log is safe even if Zenoh is slow to go."""
        try:
            self.store.close()
        finally:
            if self.session is not None:
                for entity in reversed(self._declared):
                    try:
                        entity.undeclare()
                    except Exception:  # closing anyway
                        pass
                self.session.close()
            self.session = None

    # callbacks: decode and hand off, nothing else ------------------------------
    def _robot_of(self, key: str, what: str) -> str | None:
        try:
            robot = keys.robot_of(key)
        except ValueError:
            self.queue.put(("bad", None, what, f"bad robot name in key {key!r}"))
            return None
        return robot if self.cfg.allows(robot) else None

    def _live_session(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError("the mission service is not started: call start() first")
        return self.session

    def _cb_message(self, cls: type[Prediction | EdgeStatus | Event], what: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            robot = self._robot_of(str(sample.key_expr), what)
            if robot is None:
                return
            try:
                message = cls.unpack(payload_bytes(sample))
            except DecodeError as exc:
                self.queue.put(("bad", robot, what, str(exc)))
                return
            if message.robot != robot:
                self.queue.put(("bad", robot, what, f"{cls.__name__}.robot: {message.robot!r} on the key of {robot!r}"))
            elif isinstance(message, Event):
                if self.core.admits(robot):        # a robot beyond max_robots writes nothing
                    self.store.add_event(message)  # persisted, then forwarded to the loop
                else:
                    self.queue.put(("event_refused", robot))
            else:
                self.queue.put((what, robot, message))
        return callback

    def _cb_request(self, query: Any) -> None:
        payload = payload_bytes(query)
        ctx = Request(query, payload.lstrip(b" \t\r\n")[:1] == b"{", None)
        robot = requests.FLEET_ROBOT  # the robot a bad request is counted against, if its key has none
        try:
            robot = keys.robot_of(str(query.key_expr))
            ctx.request = MissionRequest.decode(payload)
            if ctx.request.robot != robot:
                raise DecodeError("MissionRequest", "robot", f"{ctx.request.robot!r} on the key of {robot!r}")
        except (DecodeError, ValueError) as exc:
            ctx.request = None
            self.queue.put(("bad_request", ctx, robot, str(exc)))
            return
        self.queue.put(("request", ctx))

    def _cb_alive(self, sample: Any) -> None:
        robot = self._robot_of(str(sample.key_expr), "alive")
        if robot is not None:
            self.queue.put(("alive", robot, sample.kind == zenoh.SampleKind.PUT))

    def _cb_ack(self, token: str, reply: Any) -> None:
        if reply.ok is None:
            self.queue.put(("ack", token, None, f"edge error: {payload_bytes(reply.err)[:200]!r}"))
            return
        try:
            ack = Ack.unpack(payload_bytes(reply.ok))
        except DecodeError as exc:
            self.queue.put(("ack", token, None, f"bad ack from the edge: {exc}"))
            return
        self.queue.put(("ack", token, ack, ""))

    # --- the loop --------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        watchdog = systemd.Watchdog()
        systemd.notify_ready(f"mission service on map {self.map.name}")
        try:
            while not stop.is_set():
                for n in range(5000):  # then a tick, however full the queue: timeouts and telemetry go on
                    try:
                        item = self.queue.get(timeout=0.02) if n == 0 else self.queue.get_nowait()
                    except queue.Empty:
                        break
                    self._handle(item)
                self._step("tick", self.core.tick)
                watchdog.kick()
        finally:
            systemd.notify_stopping()

    def _handle(self, item: tuple) -> None:
        kind, args = item[0], item[1:]
        core = self.core
        if kind in ("telemetry_query", "map_query"):
            self._guard(kind, getattr(self, f"_answer_{kind}"), *args)
        elif kind == "request":
            (ctx,) = args
            self._step(kind, lambda now: requests.handle(core, ctx, now))
        elif kind == "bad_request":
            self._step(kind, lambda now: requests.bad_request(core, *args))
        elif kind == "bad":
            self._step(kind, lambda now: core.on_bad(*args))
        else:  # prediction, status, event, alive, ack, ack_done
            self._step(kind, lambda now: getattr(core, f"on_{kind}")(*args, now))

    def _guard(self, what: str, fn: Callable, *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception:  # a bug in one handler must not stop every robot
            self.internal_errors += 1
            log.exception("internal error in %s", what)
            return None

    def _step(self, what: str, feed: Callable[[Now], list[Effect]]) -> None:
        """Feed the core one input with the clock, then carry out what it returns."""
        effects = self._guard(what, feed, _now())
        if effects is None:
            effects = self.core.take()  # what it asked for before the error still happens
        for effect in effects:
            self._guard(f"{what}: {type(effect).__name__}", self._execute, effect)

    def _execute(self, effect: Effect) -> None:
        if isinstance(effect, Send):
            self._send(effect.command)
        elif isinstance(effect, Reply):
            ctx, reply = effect.to, effect.reply
            query = ctx.handle
            body = reply.to_json() if ctx.as_json else reply.pack()
            key = keys.mission_request(reply.robot)   # the concrete key, never the querier's wildcard
            try:
                if zenoh.KeyExpr(key).intersects(query.key_expr):
                    query.reply(key, body, encoding=JSON if ctx.as_json else BYTES)
                else:                                  # asked on a key that names no robot: still answered
                    query.reply_err(body, encoding=JSON if ctx.as_json else BYTES)
            except zenoh.ZError as exc:
                self.core.bad_log.warning(("?", "reply"), "cannot reply to %s: %s", query.key_expr, exc)
            finally:
                query.drop()
        elif isinstance(effect, Publish):
            pub = self._publishers.get((effect.robot, effect.kind))
            if pub is None:
                key = keys.telemetry(effect.robot, effect.kind)
                pub = declare_publisher(self._live_session(), key, "json")
                self._publishers[effect.robot, effect.kind] = pub
                self._declared.append(pub)
            pub.put(effect.value.to_json())
        elif isinstance(effect, PublishFleet):
            if self._fleet_pub is None:
                raise RuntimeError("the mission service is not started: call start() first")
            self._fleet_pub.put(effect.value.to_json())
        else:
            raise TypeError(f"unknown effect {effect!r}")

    def _send(self, command: Command) -> None:
        token = command.id
        handler: zenoh.handlers.Callback[zenoh.Reply] = zenoh.handlers.Callback(
            lambda reply: self._cb_ack(token, reply), lambda: self.queue.put(("ack_done", token)))
        try:
            self._live_session().get(keys.cmd(command.robot), handler, payload=command.pack(), encoding=BYTES,
                             timeout=self.cfg.dispatch_timeout_s)
        except zenoh.ZError as exc:
            why = f"cannot query the edge: {exc}"
            self._step("ack", lambda now: self.core.on_ack(token, None, why, now))

    # queries the adapter answers alone ---------------------------------------------
    def _answer_telemetry_query(self, query: Any) -> None:
        try:
            asked = zenoh.KeyExpr(str(query.key_expr))
            now = _now()
            for r in list(self.core.robots.values()):
                for kind in TELEMETRY_KINDS:
                    key = keys.telemetry(r.name, kind)
                    if asked.intersects(zenoh.KeyExpr(key)):
                        query.reply(key, self.core.telemetry(r, kind, now).to_json(), encoding=JSON)
        finally:
            query.drop()

    def _answer_map_query(self, query: Any) -> None:
        try:
            query.reply(keys.MAP, json.dumps(self.map.to_dict(), separators=(",", ":")), encoding=JSON)
        finally:
            query.drop()


def run_service(cfg: OffboardConfig) -> int:
    """Open, serve until SIGTERM/SIGINT, close (the ``hallnav offboard`` command)."""
    stop = systemd.install_stop_handlers()
    service = MissionService(cfg)
    try:
        # The router may be down at boot (or a client config may refuse to open without it):
        # keep trying rather than exit, so that systemd does not have to restart-loop us.
        while True:
            try:
                service.start()
                break
            except RuntimeError as exc:
                log.warning("%s; retrying in %g s", exc, OPEN_RETRY_S)
                if stop.wait(OPEN_RETRY_S):
                    return 0
        service.run(stop)
    finally:
        _close_within(service, CLOSE_TIMEOUT_S)
    return 0


def _close_within(service: MissionService, timeout: float) -> None:
    """Close the service, but do not let a Zenoh session that will not close hold up a stop
    (systemd would escalate to SIGKILL): after ``timeout`` seconds, log it and exit."""
    closer = threading.Thread(target=service.close, name="close", daemon=True)
    closer.start()
    closer.join(timeout)
    if closer.is_alive():
        log.warning("Zenoh session did not close within %g s; exiting without it (the mission log is "
                    "committed)", timeout)
        logging.shutdown()
        os._exit(0)
