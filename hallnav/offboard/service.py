"""The mission service: plans routes, dispatches them to robots, tracks them.

Run it with ``hallnav offboard --config deploy/config/offboard.yaml``.

Threads. Zenoh callbacks only decode (a ``DecodeError`` is counted per robot
and per key, logged, never raised) and hand off to one queue; edge events go
through the SQLite writer first (``store.Store.add_event``), so an event is on
disk before the service acts on it. All the work -- planning, replies,
commands to the edge, telemetry -- happens in ``run``'s loop thread, which
kicks the systemd watchdog every iteration. Commands to the edge are
asynchronous ``get``s whose Ack comes back through the same queue, so one slow
robot never stalls the others.

Mission states per robot::

    idle -> planned -> dispatched -> underway <-> paused -> arrived | canceled | failed

- planned: route computed and saved; dispatched: the edge acknowledged the
  route; underway: the edge reports it is driving it (status ``mission`` and
  mode following/turning, or a mission/turn event).
- A replan (confidently off route, an ``off_route`` event, a closed
  hallway on the remaining route) sends a new route with the same mission id.
- Robot offline (its ``edge/alive`` liveliness token disappears): a
  dispatched or underway mission becomes paused ("robot offline"); when the
  token is back the route is re-planned from the robot's localisation (or
  the remaining steps re-sent if it has none within ``resume_wait_s``) and
  dispatched again; after ``offline_fail_s`` offline it fails.
- Restart: missions that were planned, dispatched or underway when the
  service died are dispatched again, as above, once the robot is alive.
- stop: the edge stops, the mission becomes paused (resume continues it).
  estop: the mission fails (a person has to look at the robot; ``reset``
  clears the edge's latch, then send a new goto). A ``collision`` event also
  fails the mission; an edge ``estop`` event fails it too.
- resume sends ``resume``; if the edge refuses (it lost the route, e.g.
  after a reboot) the route is re-planned to the same destination and sent.
- The edge's own ``canceled`` event does not change the mission: the edge
  sends it when a new route replaces the old one, which is what a replan
  with the same mission id does; a mission is canceled by ``cancel`` (Ack).
"""

from __future__ import annotations

import collections
import json
import logging
import math
import os
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable

import zenoh

from hallnav.shared import route as planner
from hallnav.shared import systemd
from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.store import MissionRow, Store
from hallnav.offboard.telemetry import (
    ACTIVE_STATES,
    UNKNOWN,
    EventSummary,
    FleetEntry,
    FleetTelemetry,
    HealthTelemetry,
    MissionTelemetry,
    PoseTelemetry,
    SafetyTelemetry,
)
from hallnav.shared import keys
from hallnav.shared.mapfile import Map, load_map
from hallnav.shared.messages import (
    Ack,
    Command,
    DecodeError,
    EdgeStatus,
    Event,
    MissionReply,
    MissionRequest,
    Prediction,
)
from hallnav.shared.session import BYTES, JSON, declare_publisher, open_session, payload_bytes

log = logging.getLogger(__name__)

# The robot name operator requests about the whole fleet (close/open hallway) use.
FLEET_ROBOT = "all"
MOVING_MODES = ("following", "turning")
OPEN_RETRY_S = 2.0  # Zenoh session could not open: try again after this
CLOSE_TIMEOUT_S = 8.0  # on stop: the most a Zenoh close may take before we exit anyway
RETRY_S = 2.0  # a re-dispatch the edge did not ack is retried after this
LOG_FIRST_ERRORS = 20  # per robot and key; then one line per 1000


@dataclass
class Mission(MissionRow):
    off_count: int = 0  # consecutive confident off-route predictions
    agree_odom: float | None = None  # the robot's odometry when its localisation last agreed with the route
    last_replan: float = -math.inf  # monotonic
    inflight: bool = False  # a route command awaits its Ack
    need_dispatch: bool = False  # send the route again when the robot can take it
    resume_on_alive: bool = False
    offline_since: float | None = None
    retry_at: float = 0.0


@dataclass
class RobotState:
    name: str
    alive: bool = False
    alive_since: float = 0.0
    last_pred: Prediction | None = None
    pred_mono: float | None = None
    status: EdgeStatus | None = None
    status_mono: float | None = None
    link_up: bool = False
    link_changes: int = 0
    hallway: int | None = None  # latest filtered localisation (prediction or status)
    # Between an intersection detection and the end of the turn the camera sees
    # the square and the hallways beyond it: localisation there says nothing
    # about being off route.
    in_junction: bool = False
    predictions: int = 0
    last_seq: int | None = None
    seq_gaps: int = 0
    events: int = 0
    decode_errors: collections.Counter = field(default_factory=collections.Counter)
    latencies: collections.deque = field(default_factory=lambda: collections.deque(maxlen=2000))
    last_events: collections.deque = field(default_factory=lambda: collections.deque(maxlen=10))
    mission: Mission | None = None
    dirty: set = field(default_factory=set)
    next_publish: float = 0.0
    publishers: dict = field(default_factory=dict)

    @property
    def odometry(self) -> float | None:
        """Metres driven, from the latest edge status (None before the first)."""
        return self.status.odometry_m if self.status is not None else None


@dataclass
class Request:
    """An operator's query while it waits for its reply (maybe on an edge Ack)."""

    query: Any
    as_json: bool
    request: MissionRequest | None


@dataclass
class Pending:
    token: str
    robot: str
    command: Command
    on_ack: Callable[[Ack | None, str], None]
    started: float
    done_at: float | None = None


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


class MissionService:
    """One service for many robots; ``start`` opens Zenoh, ``run`` loops, ``close`` ends."""

    def __init__(self, cfg: OffboardConfig, map_: Map | None = None):
        self.cfg = cfg
        self.map = map_ if map_ is not None else load_map(cfg.map)
        self.map_hash = self.map.hash  # a property that hashes the whole map: compute once
        # queue.Queue, not SimpleQueue: on CPython 3.11 a signal that lands in SimpleQueue.get(timeout)
        # can leave it waiting forever, and this loop waits in get() on the main thread, where SIGTERM
        # arrives (measured: the stop hung in 2 of 8 end-to-end runs, and a signal storm hangs it at once).
        self.queue: queue.Queue = queue.Queue()
        self.store = Store(cfg.db, forward=lambda event: self.queue.put(("event", event)))
        self.closed: set[int] = self.store.closed_hallways()
        self.robots: dict[str, RobotState] = {}
        self.pending: dict[str, Pending] = {}
        self.unattributed_errors = 0  # bad payloads on keys of robots we do not know
        self.internal_errors = 0
        self.session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._next_fleet = 0.0
        self._fleet_pub = None
        self._error_log: collections.Counter = collections.Counter()
        if cfg.robots != "any":
            for name in cfg.robots:
                self._robot(name)
        for row in self.store.active_missions(ACTIVE_STATES):
            if not cfg.allows(row.robot):
                continue
            mission = Mission(**row.__dict__)
            if mission.state in ("planned", "dispatched", "underway"):
                mission.need_dispatch = True
            elif mission.reason == "robot offline":
                mission.resume_on_alive = True
                mission.offline_since = time.monotonic()
            self._robot(row.robot).mission = mission
            log.info("restored mission %s of %s (%s, step %d of %d)", mission.id, row.robot, mission.state,
                     mission.step, len(mission.steps))

    # --- Zenoh ---------------------------------------------------------------
    def start(self) -> None:
        self.session = open_session(self.cfg.zenoh)
        s = self.session
        self._declared += [
            s.declare_subscriber(keys.ANY_PREDICTION, self._cb_prediction),
            s.declare_subscriber(keys.ANY_STATUS, self._cb_status),
            s.declare_subscriber(keys.ANY_EVENT, self._cb_event),
            s.declare_queryable(keys.ANY_MISSION_REQUEST, self._cb_request),
            s.declare_queryable(keys.ANY_TELEMETRY, lambda q: self.queue.put(("telemetry_query", q))),
            s.declare_queryable(keys.MAP, lambda q: self.queue.put(("map_query", q))),
            s.liveliness().declare_subscriber(keys.ANY_EDGE_ALIVE, self._cb_alive, history=True),
        ]
        self._fleet_pub = declare_publisher(s, keys.FLEET_TELEMETRY, "json")
        self._declared.append(self._fleet_pub)
        self._declared.append(s.liveliness().declare_token(keys.OFFBOARD_ALIVE))
        log.info("mission service up: map %s (%s), %d closed hallways, db %s", self.map.name, self.map_hash,
                 len(self.closed), self.store.path)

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
                    except Exception:  # noqa: BLE001 - closing anyway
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

    def _decode(self, sample: Any, cls: type, what: str) -> tuple[str, Any] | None:
        key = str(sample.key_expr)
        robot = self._robot_of(key, what)
        if robot is None:
            return None
        try:
            message = cls.unpack(payload_bytes(sample))
        except DecodeError as exc:
            self.queue.put(("bad", robot, what, str(exc)))
            return None
        if message.robot != robot:
            self.queue.put(("bad", robot, what, f"{cls.__name__}.robot: {message.robot!r} on the key of {robot!r}"))
            return None
        return robot, message

    def _cb_prediction(self, sample: Any) -> None:
        got = self._decode(sample, Prediction, "prediction")
        if got is not None:
            self.queue.put(("prediction", got[0], got[1]))

    def _cb_status(self, sample: Any) -> None:
        got = self._decode(sample, EdgeStatus, "status")
        if got is not None:
            self.queue.put(("status", got[0], got[1]))

    def _cb_event(self, sample: Any) -> None:
        got = self._decode(sample, Event, "event")
        if got is not None:
            self.store.add_event(got[1])  # persisted, then forwarded to the loop

    def _cb_request(self, query: Any) -> None:
        key = str(query.key_expr)
        payload = payload_bytes(query)
        as_json = payload[:1] == b"{"
        try:
            robot = keys.robot_of(key)
            request = MissionRequest.decode(payload)
            if request.robot != robot:
                raise DecodeError("MissionRequest", "robot", f"{request.robot!r} on the key of {robot!r}")
        except (DecodeError, ValueError) as exc:
            self.queue.put(("bad_request", Request(query, as_json, None), str(exc)))
            return
        self.queue.put(("request", Request(query, as_json, request)))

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
                try:
                    item = self.queue.get(timeout=0.02)
                except queue.Empty:
                    item = None
                handled = 0
                while item is not None:
                    self._handle(item)
                    handled += 1
                    if handled >= 5000:
                        break
                    try:
                        item = self.queue.get_nowait()
                    except queue.Empty:
                        item = None
                self._guard(self._tick)
                watchdog.kick()
        finally:
            systemd.notify_stopping()

    def _guard(self, fn: Callable, *args: Any) -> None:
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - a bug in one handler must not stop every robot
            self.internal_errors += 1
            log.exception("internal error in %s", getattr(fn, "__name__", fn))

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        handler = {
            "prediction": self._on_prediction,
            "status": self._on_status,
            "event": self._on_event,
            "bad": self._on_bad,
            "request": self._on_request,
            "bad_request": self._on_bad_request,
            "alive": self._on_alive,
            "ack": self._on_ack,
            "ack_done": self._on_ack_done,
            "telemetry_query": self._on_telemetry_query,
            "map_query": self._on_map_query,
        }[kind]
        self._guard(handler, *item[1:])

    def _robot(self, name: str) -> RobotState:
        r = self.robots.get(name)
        if r is None:
            r = self.robots[name] = RobotState(name)
            r.dirty.update(("pose", "mission", "safety", "health"))
        return r

    # inputs -----------------------------------------------------------------
    def _on_bad(self, robot: str | None, what: str, problem: str) -> None:
        if robot is None or robot not in self.robots:
            self.unattributed_errors += 1
            tag = ("?", what)
        else:
            self.robots[robot].decode_errors[what] += 1
            tag = (robot, what)
        self._error_log[tag] += 1
        n = self._error_log[tag]
        if n <= LOG_FIRST_ERRORS or n % 1000 == 0:
            log.warning("bad %s payload from %s (%d so far): %s", what, tag[0], n, problem)

    def _on_prediction(self, robot: str, p: Prediction) -> None:
        r = self._robot(robot)
        now = time.monotonic()
        r.predictions += 1
        if r.last_seq is not None and p.seq > r.last_seq + 1:
            r.seq_gaps += p.seq - r.last_seq - 1
        r.last_seq = p.seq
        latency_ms = (time.time_ns() - p.t_capture_ns) / 1e6
        if 0.0 <= latency_ms < 1e6:
            r.latencies.append(latency_ms)
        r.last_pred, r.pred_mono = p, now
        if p.hallway_filtered is not None:
            if p.hallway_filtered != r.hallway:
                r.dirty.add("pose")
            r.hallway = p.hallway_filtered
        self._track(r, p.hallway_filtered, p.hallway_conf, now)

    def _on_status(self, robot: str, st: EdgeStatus) -> None:
        r = self._robot(robot)
        old = r.status
        r.status, r.status_mono = st, time.monotonic()
        if not r.link_up:
            r.link_up = True
            r.link_changes += 1
            r.dirty.add("health")
        if old is None or (old.mode, old.safety, old.safety_reason) != (st.mode, st.safety, st.safety_reason):
            r.dirty.add("safety")
        if st.hallway is not None and (r.pred_mono is None or r.status_mono - r.pred_mono > 1.0):
            r.hallway = st.hallway
        m = r.mission
        if m is None or st.mission != m.id or m.inflight:
            return
        if st.route_step is not None and st.route_step < len(m.steps) and st.route_step != m.step:
            m.step = st.route_step
            r.dirty.add("mission")
        if m.state == "dispatched" and st.mode in MOVING_MODES:
            self._set_state(r, "underway")

    def _on_event(self, event: Event) -> None:
        r = self._robot(event.robot)
        r.events += 1
        r.last_events.append(EventSummary(t=event.t_ns / 1e9, kind=event.kind, detail=event.detail,
                                          hallway=event.hallway))
        r.dirty.add("safety")
        m = r.mission
        active = m is not None and m.state in ACTIVE_STATES and event.mission in (None, m.id)
        kind = event.kind
        if kind == "turn_done" and event.hallway:
            r.hallway = event.hallway
        if kind in ("intersection", "turn_start"):
            r.in_junction = True
        elif kind in ("turn_done", "mission_started", "arrived", "canceled"):
            r.in_junction = False
        if kind in ("intersection", "turn_start", "turn_done") and m is not None:
            m.off_count = 0
        if not active:
            return
        if kind in ("turn_done", "intersection", "turn_start", "mission_started") and m.state == "dispatched":
            self._set_state(r, "underway")
        if kind == "turn_done" and event.hallway:
            self._track(r, event.hallway, 1.0, time.monotonic())
        elif kind == "arrived":
            m.step = len(m.steps) - 1
            self._set_state(r, "arrived", "")
        elif kind == "off_route" and m.state in ("dispatched", "underway") and not m.inflight:
            start = r.hallway or event.hallway  # the event's hallway is the step it expected
            if start:
                self._replan(r, m, start, "off_route event")
        elif kind == "estop":
            self._set_state(r, "failed", f"emergency stop on the robot: {event.detail}".strip(": "))
        elif kind == "collision":
            self._set_state(r, "failed", f"collision: {event.detail}".strip(": "))
        elif kind == "paused" and m.state in ("dispatched", "underway"):
            self._set_state(r, "paused", event.detail or "paused on the robot")
        elif kind == "resumed" and m.state == "paused" and not m.resume_on_alive:
            self._set_state(r, "underway", "")

    def _on_alive(self, robot: str, alive: bool) -> None:
        r = self._robot(robot)
        if r.alive == alive:
            return
        r.alive = alive
        r.dirty.add("health")
        m = r.mission
        now = time.monotonic()
        if alive:
            r.alive_since = now
            log.info("robot %s is online", robot)
            if m is not None and m.resume_on_alive and m.state == "paused":
                m.need_dispatch = True
            return
        log.warning("robot %s went offline", robot)
        if m is not None and m.state in ("planned", "dispatched", "underway"):
            m.resume_on_alive, m.offline_since = True, now
            m.need_dispatch = False
            self._set_state(r, "paused", "robot offline")

    # progress and replanning ---------------------------------------------------
    def _track(self, r: RobotState, hallway: int | None, conf: float, now: float) -> None:
        m = r.mission
        if m is None or hallway is None or m.inflight or m.state not in ("dispatched", "underway"):
            return
        if r.in_junction or (r.status is not None and r.status.mode != "following"):
            return  # only a robot following a hallway can be off its route
        if m.step > 0 and hallway == m.steps[m.step - 1].hallway:
            return  # the localisation filter still remembers the hallway just left
        odometry = r.odometry
        remaining = [s.hallway for s in m.steps[m.step:]]
        if hallway in remaining:
            index = m.step + remaining.index(hallway)
            if index != m.step:
                m.step = index
                r.dirty.add("mission")
            m.off_count = 0
            m.agree_odom = odometry
            return
        if conf < self.cfg.replan.confidence:
            return
        if odometry is not None and m.agree_odom is not None and odometry - m.agree_odom < self.cfg.replan.travel_m:
            return  # it has not driven since the localisation agreed: it is still where the route has it
        m.off_count += 1
        if m.off_count >= self.cfg.replan.persistence and now - m.last_replan >= self.cfg.replan.cooldown_s:
            self._replan(r, m, hallway, f"off route: in hallway {hallway}")

    def _replan(self, r: RobotState, m: Mission, start: int, why: str, reply_to: Any = None,
                count: bool = True) -> None:
        try:
            plan = planner.plan_route(self.map, start, m.dest, self.closed)
        except planner.PlanError as exc:
            self._set_state(r, "failed", f"replan failed: {exc}")
            if reply_to is not None:
                self._reply(reply_to, r.name, exc.code, str(exc), m)
            return
        log.info("%s: replanning mission %s (%s): %s", r.name, m.id, why, " ".join(map(str, plan.hallways)))
        m.steps, m.step, m.off_count, m.last_replan = plan.steps, 0, 0, time.monotonic()
        m.agree_odom = r.odometry  # planned from where it is
        if count:
            m.replans += 1
        r.dirty.add("mission")
        self.store.save_mission(m)
        self._dispatch(r, m, reply_to)

    def _dispatch(self, r: RobotState, m: Mission, reply_to: Any = None) -> None:
        """Send ``m``'s route (same mission id); the state follows the Ack."""
        m.inflight = True
        m.need_dispatch = False

        def done(ack: Ack | None, error: str) -> None:
            m.inflight = False
            if r.mission is not m or m.state not in ACTIVE_STATES:
                if reply_to is not None:
                    self._reply(reply_to, r.name, "refused", "the mission was replaced before the edge answered", m)
                return
            if ack is not None and ack.accepted:
                m.resume_on_alive, m.offline_since = False, None
                if m.state in ("planned", "paused"):
                    self._set_state(r, "dispatched", "", wait=True)
                else:
                    self.store.save_mission(m, wait=reply_to is not None)
                if reply_to is not None:
                    self._reply(reply_to, r.name, "ok", "", m)
                return
            if ack is not None:
                self._set_state(r, "failed", f"the edge refused the route: {ack.reason}", wait=True)
                if reply_to is not None:
                    self._reply(reply_to, r.name, "refused", f"the edge refused the route: {ack.reason}", m)
                return
            if reply_to is not None:
                self._set_state(r, "failed", f"the edge did not acknowledge the route: {error}", wait=True)
                self._reply(reply_to, r.name, "timeout", f"robot {r.name} did not acknowledge the route: {error}", m)
                return
            log.warning("%s: route of mission %s not acknowledged (%s); retrying", r.name, m.id, error)
            m.need_dispatch, m.retry_at = True, time.monotonic() + RETRY_S

        self._send(r.name, "route", done, mission=m.id, steps=m.steps)

    def _send(self, robot: str, kind: str, on_ack: Callable[[Ack | None, str], None], **fields: Any) -> None:
        token = uuid.uuid4().hex[:16]
        command = Command(robot=robot, kind=kind, id=token, map=self.map_hash if kind == "route" else None,
                          t_ns=time.time_ns(), sender="offboard", **fields)
        self.pending[token] = Pending(token, robot, command, on_ack, time.monotonic())
        handler = zenoh.handlers.Callback(lambda reply: self._cb_ack(token, reply),
                                          lambda: self.queue.put(("ack_done", token)))
        try:
            self.session.get(keys.cmd(robot), handler, payload=command.pack(), encoding=BYTES,
                             timeout=self.cfg.dispatch_timeout_s)
        except zenoh.ZError as exc:
            self.pending.pop(token, None)
            on_ack(None, f"cannot query the edge: {exc}")

    def _on_ack(self, token: str, ack: Ack | None, error: str) -> None:
        p = self.pending.pop(token, None)
        if p is not None:
            p.on_ack(ack, error)

    def _on_ack_done(self, token: str) -> None:
        p = self.pending.get(token)
        if p is not None:
            p.done_at = time.monotonic()

    def _set_state(self, r: RobotState, state: str, reason: str | None = None, wait: bool = False) -> None:
        m = r.mission
        if m is None:
            return
        if m.state != state:
            log.info("%s: mission %s %s -> %s%s", r.name, m.id, m.state, state, f" ({reason})" if reason else "")
        m.state = state
        if reason is not None:
            m.reason = reason
        if state not in ACTIVE_STATES:
            m.need_dispatch = m.resume_on_alive = False
        r.dirty.add("mission")
        self.store.save_mission(m, wait=wait)

    # operator requests ----------------------------------------------------------
    def _reply(self, ctx: Request, robot: str, code: str, reason: str = "", m: Mission | None = None,
               detail: str = "") -> None:
        query, as_json = ctx.query, ctx.as_json
        reply = MissionReply(robot=robot, ok=code == "ok", code=code, reason=reason[:300],
                             mission=m.id if m else None, state=m.state if m else None,
                             steps=m.steps if m else (), detail=detail[:4000])
        request = ctx.request
        if request is not None:
            args = {k: v for k, v in (("dest", request.dest), ("hallway", request.hallway)) if v is not None}
            self.store.add_command(robot, request.op, args, request.sender, code, reason)
        try:
            query.reply(query.key_expr, reply.to_json() if as_json else reply.pack(),
                        encoding=JSON if as_json else BYTES)
        except zenoh.ZError as exc:
            log.warning("cannot reply to %s: %s", query.key_expr, exc)
        finally:
            query.drop()

    def _on_bad_request(self, ctx: Request, problem: str) -> None:
        try:
            robot = keys.robot_of(str(ctx.query.key_expr))
        except ValueError:
            robot = FLEET_ROBOT
        if robot in self.robots:
            self.robots[robot].decode_errors["request"] += 1
        else:
            self.unattributed_errors += 1
        log.warning("bad mission request on %s: %s", ctx.query.key_expr, problem)
        self._reply(ctx, robot, "bad_request", problem)

    def _on_request(self, query: Request) -> None:
        req = query.request
        if req.op in ("close_hallway", "open_hallway"):
            self._op_hallway(query, req)
            return
        if not self.cfg.allows(req.robot):
            self._reply(query, req.robot, "unknown_robot", f"robot {req.robot!r} is not served by this mission service")
            return
        r = self.robots.get(req.robot)
        if req.op == "status":
            if r is None:
                self._reply(query, req.robot, "unknown_robot", f"robot {req.robot!r} has never been seen")
                return
            detail = json.dumps({"mission": json.loads(self._telemetry(r, "mission").to_json()),
                                 "pose": json.loads(self._telemetry(r, "pose").to_json())})
            self._reply(query, r.name, "ok", "", r.mission, detail if len(detail) <= 4000 else "")
            return
        if r is None or not r.alive:
            if req.op == "cancel" and r is not None and r.mission is not None and r.mission.state in ACTIVE_STATES:
                self._set_state(r, "canceled", "canceled while the robot was offline", wait=True)
                self._reply(query, r.name, "ok", "robot offline: mission canceled here only", r.mission)
                return
            if req.op in ("pause", "stop") and r is not None and r.mission is not None \
                    and r.mission.state == "paused":
                self._reply(query, r.name, "ok", "robot offline: mission already paused", r.mission)
                return
            if req.op == "estop" and r is not None and r.mission is not None and r.mission.state in ACTIVE_STATES:
                self._set_state(r, "failed", "emergency stop", wait=True)
            self._reply(query, req.robot, "robot_offline",
                        f"robot {req.robot} is offline (no liveliness token {keys.edge_alive(req.robot)})",
                        r.mission if r else None)
            return
        getattr(self, f"_op_{req.op}")(query, r, req)

    def _op_goto(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        if not req.dest:
            self._reply(query, r.name, "bad_request", "goto needs a destination (hallway ID or place name)")
            return
        if r.hallway is None:
            self._reply(query, r.name, "refused", f"robot {r.name}'s hallway is not known yet (no filtered localisation)")
            return
        try:
            plan = planner.plan_route(self.map, r.hallway, req.dest, self.closed)
        except planner.PlanError as exc:
            self._reply(query, r.name, exc.code, str(exc))
            return
        old = r.mission
        if old is not None and old.state in ACTIVE_STATES:
            self._set_state(r, "canceled", f"replaced by a goto {req.dest}")
        m = Mission(id=req.id or f"{r.name}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}",
                    robot=r.name, dest=req.dest, dest_hallway=plan.dest, stop_at=plan.stop_at, state="planned",
                    steps=plan.steps, step=0, replans=0, agree_odom=r.odometry)
        r.mission = m
        self._set_state(r, "planned", "", wait=True)
        self._dispatch(r, m, reply_to=query)

    def _edge_op(self, query: Request, r: RobotState, kind: str, on_accept: Callable[[], None] | None,
                 on_refuse: Callable[[Ack], bool] | None = None) -> None:
        """Send a plain command; reply with what the edge said."""
        m = r.mission

        def done(ack: Ack | None, error: str) -> None:
            if ack is None:
                self._reply(query, r.name, "timeout", f"robot {r.name} did not acknowledge {kind}: {error}", r.mission)
            elif not ack.accepted:
                if on_refuse is not None and on_refuse(ack):
                    return
                self._reply(query, r.name, "refused", f"robot {r.name} refused {kind}: {ack.reason}", r.mission)
            else:
                if on_accept is not None:
                    on_accept()
                self.store.flush()
                self._reply(query, r.name, "ok", ack.reason, r.mission)

        self._send(r.name, kind, done, mission=m.id if m is not None and m.state in ACTIVE_STATES else None)

    def _active(self, r: RobotState, query: Request, op: str, states: tuple[str, ...]) -> Mission | None:
        m = r.mission
        if m is None or m.state not in states:
            what = f"its mission is {m.state}" if m is not None else "it has no mission"
            self._reply(query, r.name, "refused", f"cannot {op} robot {r.name}: {what}", m)
            return None
        return m

    def _op_pause(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        m = self._active(r, query, "pause", ("dispatched", "underway"))
        if m is not None:
            self._edge_op(query, r, "pause", lambda: self._set_state(r, "paused", "paused by operator"))

    def _op_resume(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        m = self._active(r, query, "resume", ("paused",))
        if m is None:
            return

        def refused(ack: Ack) -> bool:
            start = r.hallway
            if start is None:
                return False
            log.info("%s: edge refused resume (%s); sending the route again", r.name, ack.reason)
            self._replan(r, m, start, "resume", reply_to=query, count=False)
            return True

        if m.resume_on_alive or m.need_dispatch:
            self._replan(r, m, r.hallway or m.steps[m.step].hallway, "resume", reply_to=query, count=False)
            return
        self._edge_op(query, r, "resume", lambda: self._set_state(r, "underway", ""), refused)

    def _op_cancel(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        m = self._active(r, query, "cancel", ACTIVE_STATES)
        if m is not None:
            self._edge_op(query, r, "cancel", lambda: self._set_state(r, "canceled", "canceled by operator"))

    def _op_stop(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        def stopped() -> None:
            if r.mission is not None and r.mission.state in ("planned", "dispatched", "underway"):
                self._set_state(r, "paused", "stopped by operator")
        self._edge_op(query, r, "stop", stopped)

    def _op_estop(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        if r.mission is not None and r.mission.state in ACTIVE_STATES:
            self._set_state(r, "failed", "emergency stop by operator")
        self._edge_op(query, r, "estop", None)

    def _op_reset(self, query: Request, r: RobotState, req: MissionRequest) -> None:
        self._edge_op(query, r, "reset", None)

    def _op_hallway(self, query: Request, req: MissionRequest) -> None:
        hid = req.hallway
        if hid is None and req.dest is not None and req.dest.strip().isdigit():
            hid = int(req.dest)
        if hid is None or hid not in self.map.directed:
            self._reply(query, req.robot, "bad_request",
                        f"{req.op} needs a directed hallway ID of map {self.map.name!r}, got {hid if hid is not None else req.dest!r}")
            return
        h = self.map.directed[hid]
        both = (h.id, h.reverse_id)
        closing = req.op == "close_hallway"
        for x in both:
            self.store.set_closed(x, closing, wait=False)
        if closing:
            self.closed.update(both)
        else:
            self.closed.difference_update(both)
        self.store.flush()
        replanned = []
        if closing:
            for r in self.robots.values():
                m = r.mission
                if m is None or m.state not in ("dispatched", "underway") or m.inflight:
                    continue
                if planner.uses_closed(self.map, m.steps[m.step:], self.closed):
                    self._replan(r, m, r.hallway or m.steps[m.step].hallway, f"hallway {h.id}/{h.reverse_id} closed")
                    replanned.append(r.name)
        what = "closed" if closing else "opened"
        detail = json.dumps({"closed": sorted(self.closed), "replanned": replanned})
        self._reply(query, req.robot, "ok", f"hallway {h.id}/{h.reverse_id} {what}", detail=detail)

    # queries ------------------------------------------------------------------------
    def _on_telemetry_query(self, query: Any) -> None:
        try:
            asked = zenoh.KeyExpr(str(query.key_expr))
            for r in list(self.robots.values()):
                for kind in ("pose", "mission", "safety", "health"):
                    key = keys.telemetry(r.name, kind)
                    if asked.intersects(zenoh.KeyExpr(key)):
                        query.reply(key, self._telemetry(r, kind).to_json(), encoding=JSON)
        finally:
            query.drop()

    def _on_map_query(self, query: Any) -> None:
        try:
            query.reply(keys.MAP, json.dumps(self.map.to_dict(), separators=(",", ":")), encoding=JSON)
        finally:
            query.drop()

    # telemetry ----------------------------------------------------------------------
    def _telemetry(self, r: RobotState, kind: str) -> Any:
        now = time.time()
        st, p, m = r.status, r.last_pred, r.mission
        if kind == "pose":
            return PoseTelemetry(robot=r.name, t=now, hallway=r.hallway, hallway_raw=p.hallway if p else None,
                                 hallway_conf=p.hallway_conf if p else 0.0, intersection=p.intersection if p else 0.0,
                                 goal=p.goal if p else None, seq=p.seq if p else 0,
                                 age_s=time.monotonic() - r.pred_mono if r.pred_mono is not None else None)
        if kind == "mission":
            return MissionTelemetry(robot=r.name, t=now, id=m.id if m else None, state=m.state if m else "idle",
                                    dest=m.dest if m else None, dest_hallway=m.dest_hallway if m else None,
                                    steps=m.steps if m else (), step=m.step if m else None,
                                    replans=m.replans if m else 0, reason=m.reason if m else "")
        if kind == "safety":
            return SafetyTelemetry(robot=r.name, t=now, state=st.safety if st else UNKNOWN,
                                   reason=st.safety_reason if st else "", mode=st.mode if st else UNKNOWN,
                                   last_events=tuple(r.last_events))
        lat = list(r.latencies)
        return HealthTelemetry(
            robot=r.name, t=now, frame_hz=st.frame_hz if st else 0.0, infer_ms=st.infer_ms if st else 0.0,
            e2e_ms=st.e2e_ms if st else 0.0, edge_drops=st.drops if st else 0, predictions=r.predictions,
            seq_gaps=r.seq_gaps, events=r.events, decode_errors=sum(r.decode_errors.values()),
            decode_errors_by_key=dict(r.decode_errors), latency_p50_ms=_percentile(lat, 0.50),
            latency_p99_ms=_percentile(lat, 0.99), link="up" if r.link_up else "down",
            link_changes=r.link_changes, edge_alive=r.alive, map_match=(st.map == self.map_hash) if st else None)

    def _publish(self, r: RobotState, kinds: set[str] | tuple[str, ...]) -> None:
        for kind in kinds:
            pub = r.publishers.get(kind)
            if pub is None:
                pub = r.publishers[kind] = declare_publisher(self.session, keys.telemetry(r.name, kind), "json")
                self._declared.append(pub)
            pub.put(self._telemetry(r, kind).to_json())

    def _fleet(self) -> FleetTelemetry:
        entries = []
        for r in self.robots.values():
            st, m = r.status, r.mission
            entries.append(FleetEntry(robot=r.name, alive=r.alive, link="up" if r.link_up else "down",
                                      mode=st.mode if st else UNKNOWN, safety=st.safety if st else UNKNOWN,
                                      hallway=r.hallway, mission=m.id if m else None,
                                      state=m.state if m else "idle", dest=m.dest if m else None,
                                      step=m.step if m else None))
        return FleetTelemetry(t=time.time(), map=self.map_hash, robots=tuple(entries),
                              decode_errors=self.unattributed_errors)

    def _tick(self) -> None:
        now = time.monotonic()
        for token, p in list(self.pending.items()):
            if (p.done_at is not None and now - p.done_at > 0.05) or now - p.started > self.cfg.dispatch_timeout_s + 2.0:
                del self.pending[token]
                p.on_ack(None, f"no Ack within {self.cfg.dispatch_timeout_s:g} s")
        period = 1.0 / self.cfg.telemetry_hz
        for r in self.robots.values():
            link_up = r.status_mono is not None and now - r.status_mono <= self.cfg.link_timeout_s
            if link_up != r.link_up:
                r.link_up = link_up
                r.link_changes += 1
                r.dirty.add("health")
            m = r.mission
            if m is not None:
                if m.need_dispatch and not m.inflight and r.alive and now >= m.retry_at and \
                        (self._fresh_hallway(r) is not None or now - r.alive_since >= self.cfg.resume_wait_s):
                    self._resume_dispatch(r, m)
                elif m.resume_on_alive and m.offline_since is not None and m.state == "paused" \
                        and now - m.offline_since > self.cfg.offline_fail_s:
                    self._set_state(r, "failed", f"robot offline for more than {self.cfg.offline_fail_s:g} s")
            if now >= r.next_publish:
                r.next_publish = now + period
                r.dirty.clear()
                self._publish(r, ("pose", "mission", "safety", "health"))
            elif r.dirty:
                kinds, r.dirty = r.dirty, set()
                self._publish(r, kinds)
        if now >= self._next_fleet:
            self._next_fleet = now + 1.0 / self.cfg.fleet_hz
            self._fleet_pub.put(self._fleet().to_json())

    @staticmethod
    def _fresh_hallway(r: RobotState) -> int | None:
        """The robot's hallway if a prediction or status told it since the robot (re)appeared."""
        fresh = [t for t in (r.pred_mono, r.status_mono) if t is not None and t >= r.alive_since]
        return r.hallway if fresh else None

    def _resume_dispatch(self, r: RobotState, m: Mission) -> None:
        """Send a restored or offline-paused mission again, from where the robot is."""
        hallway = self._fresh_hallway(r)
        if hallway is not None:
            self._replan(r, m, hallway, "resume after restart or reconnect", count=False)
        else:
            log.info("%s: no localisation yet; re-sending the remaining %d steps of %s", r.name,
                     len(m.steps) - m.step, m.id)
            m.steps, m.step = tuple(m.steps[m.step:]), 0
            self._dispatch(r, m)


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

