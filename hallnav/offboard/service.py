"""The mission service's Zenoh adapter: plans, dispatches and tracks robots' missions.

Run it with ``hallnav offboard --config deploy/config/offboard.yaml``.

The rules are pure, in ``mission`` and ``requests``: they take the clock and
return what to do. This module owns the session and every Zenoh call, the
loop, the watchdog. Events an edge sent while the service was away are asked
for again (``hallnav/<r>/edge/events``) and stored once each.

Threads. Zenoh callbacks only decode (a ``DecodeError`` is counted per robot
and per key, logged, never raised) and hand off to one inbox; edge events go
through the SQLite writer first (``store.Store.add_event``), so an event is on
disk before the service acts on it. ``run``'s loop thread feeds each item and
the clock to the core and carries out the effects it returns; every
``TICK_S`` it ticks the core (timeouts, telemetry) and kicks the systemd
watchdog. Commands to the edge are asynchronous ``get``s whose Ack comes back
through the inbox: one slow robot never stalls the others.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from hallnav.offboard import requests
from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.effects import Effect, Now, Publish, PublishFleet, Reply, Send
from hallnav.offboard.intake import Inbox, Intake
from hallnav.offboard.mission import TELEMETRY_KINDS, Missions
from hallnav.offboard.store import Store
from hallnav.shared import keys, systemd
from hallnav.shared.mapfile import Map, load_map
from hallnav.shared.messages import (
    Command,
    EdgeStatus,
    Event,
    EventsRequest,
    Prediction,
)
from hallnav.shared.session import BYTES, JSON, declare_publisher, open_session

log = logging.getLogger(__name__)

TICK_S = 0.01      # the core's tick walks every robot: at most this often, not after every input
IDLE_WAIT_S = 0.02  # the loop wakes at least this often
BATCH = 5000       # inputs handled between ticks at most, however full the inbox: timeouts and telemetry go on


def _now() -> Now:
    return Now(time.monotonic(), time.time())


class MissionService:
    """One service for many robots; ``start`` opens Zenoh, ``run`` loops, ``close`` ends."""

    def __init__(self, cfg: OffboardConfig, map_: Map | None = None):
        self.cfg = cfg
        self.map = map_ if map_ is not None else load_map(cfg.map)
        # Not SimpleQueue: on CPython 3.11 a signal that lands in SimpleQueue.get(timeout) can leave it
        # waiting forever, and this loop waits on the main thread, where SIGTERM arrives (measured: the stop
        # hung in 2 of 8 end-to-end runs). The inbox waits on a threading.Event, as queue.Queue did.
        self.inbox = Inbox()
        self.store = Store(cfg.db, forward=lambda event: self.inbox.put(("event", event)))
        self.core = Missions(cfg, self.map, self.store, _now())
        self.internal_errors = 0
        self.intake = Intake(cfg, self.core, self.store, self.inbox)
        core = self.core   # the inbox items that are the core's inputs, fed with the clock after their arguments
        self._inputs: dict[str, Callable[..., list[Effect]]] = {
            "prediction": core.on_prediction, "status": core.on_status, "event": core.on_event,
            "event_refused": core.on_event_refused, "alive": core.on_alive, "ack": core.on_ack,
            "ack_done": core.on_ack_done}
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
            s.declare_subscriber(keys.ANY_PREDICTION, self.intake.message(Prediction, "prediction")),
            s.declare_subscriber(keys.ANY_STATUS, self.intake.message(EdgeStatus, "status")),
            s.declare_subscriber(keys.ANY_EVENT, self.intake.message(Event, "event")),
            s.declare_queryable(keys.ANY_MISSION_REQUEST, self.intake.request),
            s.declare_queryable(keys.ANY_TELEMETRY, lambda q: self.inbox.put(("telemetry_query", q))),
            s.declare_queryable(keys.MAP, lambda q: self.inbox.put(("map_query", q))),
            s.liveliness().declare_subscriber(keys.ANY_EDGE_ALIVE, self.intake.alive, history=True),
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
                for entity in [*self._publishers.values(), *reversed(self._declared)]:
                    try:
                        entity.undeclare()
                    except Exception:  # closing anyway
                        pass
                self.session.close()
            self.session = None

    def _live_session(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError("the mission service is not started: call start() first")
        return self.session

    def _replay(self, robot: str) -> None:
        """Ask ``robot``'s edge for the events after the newest stored; each arrives like a live one."""
        boot, after = self.store.last_event(robot)
        on_event = self.intake.message(Event, "event")
        self._live_session().get(keys.events(robot), lambda reply: reply.ok is not None and on_event(reply.ok),
                                 payload=EventsRequest(robot=robot, boot=boot, after=after).pack(), timeout=5.0,
                                 consolidation=zenoh.ConsolidationMode.NONE)   # every reply: one per event

    # --- the loop --------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        watchdog = systemd.Watchdog()
        systemd.notify_ready(f"mission service on map {self.map.name}")
        inbox, next_tick, handled = self.inbox, 0.0, False
        try:
            while not stop.is_set():
                # Idle, sleep; after an input, only until the tick that publishes what it changed.
                inbox.wait(min(IDLE_WAIT_S, next_tick - time.monotonic()) if handled else IDLE_WAIT_S)
                for _ in range(BATCH):
                    item = inbox.pop()
                    if item is None:
                        break
                    self._handle(item)
                    handled = True
                mono = time.monotonic()
                if mono >= next_tick:
                    next_tick, handled = mono + TICK_S, False
                    self._step("tick", self.core.tick)
                    watchdog.kick()
        finally:
            systemd.notify_stopping()

    def _handle(self, item: tuple) -> None:
        kind, args = item[0], item[1:]
        on_input = self._inputs.get(kind)
        if on_input is not None:   # first: predictions and status are nearly every item
            self._step(kind, lambda now: on_input(*args, now))
            return
        core = self.core
        if kind in ("telemetry_query", "map_query"):
            self._guard(kind, getattr(self, f"_answer_{kind}"), *args)
        elif kind == "replay":
            self._guard(kind, self._replay, *args)
        elif kind == "request":
            (ctx,) = args
            self._step(kind, lambda now: requests.handle(core, ctx, now))
        elif kind == "bad_request":
            self._step(kind, lambda now: requests.bad_request(core, *args))
        elif kind == "bad":
            self._step(kind, lambda now: core.on_bad(*args))
        else:   # none other is put; a bug that puts one is counted as an internal error, as any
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
            pub.put(effect.value.to_json())
        elif isinstance(effect, PublishFleet):
            if self._fleet_pub is None:
                raise RuntimeError("the mission service is not started: call start() first")
            self._fleet_pub.put(effect.value.to_json())
            for gone in [k for k in self._publishers if k[0] not in self.core.robots]:   # robots it forgot
                self._publishers.pop(gone).undeclare()
        else:
            raise TypeError(f"unknown effect {effect!r}")

    def _send(self, command: Command) -> None:
        token = command.id
        handler: zenoh.handlers.Callback[zenoh.Reply] = zenoh.handlers.Callback(
            lambda reply: self.intake.ack(token, reply), lambda: self.inbox.put(("ack_done", token)))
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
