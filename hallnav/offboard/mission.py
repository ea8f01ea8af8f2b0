"""The mission state machine of the offboard service (pure: no Zenoh, no threads, no clock).

States per robot::

    idle -> planned -> dispatched -> underway <-> paused -> arrived | canceled | failed

- planned: route computed and saved; dispatched: the edge acknowledged the
  route; underway: the edge reports it is driving it (status ``mission`` and
  mode following/turning, or a mission/turn event).
- A replan (confidently off route, an ``off_route`` event, a closed or
  blocked hallway on the remaining route) sends a new route with the same
  mission id; from a known place in the robot's hallway it may start by
  turning back (``blocked.position``, ``route.plan_route``).
- blocked (an edge event): the hallway is avoided like a closed one for
  ``replan.blocked_ttl_s`` (``blocked.Avoided``) and the mission re-planned
  from its reverse, reason ``blocked: <detail>``; no other way: it fails
  (``blocked: hallway H, no other way``) and the edge is told to cancel.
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

Driving it. Every input comes with the clock its caller read (``Now``) and
every entry point returns what is to be done, as values, in order::

    core = Missions(cfg, map_, store, now)
    for effect in core.on_prediction("r1", prediction, now):
        ...  # Send: query the edge; Reply: answer an operator; Publish/PublishFleet: telemetry

A ``Send`` is answered by feeding its Ack (or None and why) back with
``on_ack(command.id, ack, error, now)``; a request handle (``Request.handle``)
is the caller's and comes back untouched in the ``Reply``. Operator requests
are in ``requests``. The SQLite store is passed in: missions are saved here
(``wait=True`` where the operator is told "ok" afterwards); edge events are
persisted by the caller before they reach ``on_event``.
"""

from __future__ import annotations

import logging
import uuid
import zlib
from typing import Any

from hallnav.offboard import blocked
from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.effects import Effect, Now, OnAck, Publish, PublishFleet, Reply, Request, Send
from hallnav.offboard.state import Mission, Pending, RobotState
from hallnav.offboard.store import Store
from hallnav.offboard.telemetry import (
    ACTIVE_STATES,
    EventSummary,
    fleet_telemetry,
    robot_telemetry,
)
from hallnav.shared import route as planner
from hallnav.shared.mapfile import Map
from hallnav.shared.messages import (
    INT64_MAX,
    Ack,
    Command,
    EdgeStatus,
    Event,
    Message,
    MissionReply,
    Prediction,
    clip,
)
from hallnav.shared.ratelog import Throttled

log = logging.getLogger(__name__)

MOVING_MODES = ("following", "turning")
RETRY_S = 2.0  # a re-dispatch the edge did not ack is retried after this
LOG_FIRST_ERRORS = 20  # per robot and key; then one line per 1000
MAX_SEQ_GAP = 10_000  # a larger jump in a prediction's seq is a restart, not 10,000 lost frames
TELEMETRY_KINDS = ("pose", "mission", "safety", "health")


def _phase(name: str) -> float:
    """A fraction in (0, 1] that stays the same for a robot's name (not hash(): that changes per process)."""
    return (zlib.crc32(name.encode()) % 1000 + 1) / 1000.0


class Missions:
    """Every robot's mission and link state; inputs in, effects out (see the module docstring)."""

    def __init__(self, cfg: OffboardConfig, map_: Map, store: Store, now: Now):
        self.cfg = cfg
        self.map = map_
        self.map_hash = map_.hash  # a property that hashes the whole map: compute once
        self.store = store
        self.closed = blocked.Avoided(store.closed_hallways())   # and the hallways found blocked
        self.robots: dict[str, RobotState] = {}
        self.pending: dict[str, Pending] = {}
        self.unattributed_errors = 0  # bad payloads on keys of robots we do not know (or have forgotten)
        self._next_fleet = 0.0
        self.bad_log = Throttled(log, first=LOG_FIRST_ERRORS, every=1000)
        self.robots_refused = 0  # inputs ignored because max_robots robots are served already
        self._out: list[Effect] = []
        if cfg.robots != "any":
            for name in cfg.robots:
                self.robot(name)
        for row in store.active_missions(ACTIVE_STATES):
            if not cfg.allows(row.robot):
                continue
            mission = Mission(**row.__dict__)
            if mission.state in ("planned", "dispatched", "underway"):
                mission.need_dispatch = True
            elif mission.reason == "robot offline":
                mission.resume_on_alive = True
                mission.offline_since = now.mono
            restored = self.robot(row.robot)
            restored.mission, restored.heard_mono = mission, now.mono   # its time to be forgotten starts now
            restored.in_junction = store.in_junction(row.robot)   # mid-turn, what it sees ahead is not off route
            log.info("restored mission %s of %s (%s, step %d of %d)", mission.id, row.robot, mission.state,
                     mission.step, len(mission.steps))

    def take(self) -> list[Effect]:
        """The effects produced so far (every entry point returns them; after an error, call it)."""
        out, self._out = self._out, []
        return out

    def robot(self, name: str) -> RobotState:
        r = self.robots.get(name)
        if r is None:
            r = self.robots[name] = RobotState(name)
            r.dirty.update(TELEMETRY_KINDS)
        return r

    def admits(self, name: str) -> bool:
        """Whether input for ``name`` is taken: a robot known already, or room for one more."""
        return name in self.robots or len(self.robots) < self.cfg.max_robots

    def _heard(self, name: str, now: Now) -> RobotState | None:
        """The robot that sent something now, or None (counted) when the service is full."""
        if not self.admits(name):
            self.robots_refused += 1
            self.bad_log.warning(("?", "robot limit"), "ignored robot %s: already serving max_robots = %d",
                                 name, self.cfg.max_robots)
            return None
        r = self.robot(name)
        r.heard_mono = now.mono
        return r

    def _forget_silent(self, now: Now) -> None:
        """Drop robots gone for ``forget_after_s``: offline, no active mission, not in the config's list."""
        for name, r in list(self.robots.items()):
            listed = not isinstance(self.cfg.robots, str) and name in self.cfg.robots
            active = r.mission is not None and r.mission.state in ACTIVE_STATES
            if not (listed or active or r.alive) and now.mono - r.heard_mono > self.cfg.forget_after_s:
                log.info("forgetting robot %s: not heard from for %.0f s", name, now.mono - r.heard_mono)
                self.unattributed_errors += sum(r.decode_errors.values())   # its bad payloads stay counted
                del self.robots[name]

    def telemetry(self, r: RobotState, kind: str, now: Now) -> Message:
        fraction = self.position(r, r.hallway) if kind == "pose" and r.hallway is not None else None
        return robot_telemetry(r, kind, self.map_hash, now.wall, now.mono, self.map, fraction)

    # inputs -----------------------------------------------------------------
    def on_bad(self, robot: str | None, what: str, problem: str) -> list[Effect]:
        """A payload that did not decode (``robot`` None: not attributable)."""
        if robot is None or robot not in self.robots:
            self.unattributed_errors += 1
            tag = ("?", what)
        else:
            self.robots[robot].decode_errors[what] += 1
            tag = (robot, what)
        self.bad_log.warning(tag, "bad %s payload from %s: %s", what, tag[0], problem)
        return self.take()

    def on_prediction(self, robot: str, p: Prediction, now: Now) -> list[Effect]:
        r = self._heard(robot, now)
        if r is None:
            return self.take()
        r.predictions += 1
        if r.last_seq is not None and 1 < p.seq - r.last_seq <= MAX_SEQ_GAP:
            r.seq_gaps = min(r.seq_gaps + p.seq - r.last_seq - 1, INT64_MAX)
        r.last_seq = p.seq   # a bigger jump, or back: the edge restarted (or lies); not lost predictions
        latency_ms = now.wall * 1e3 - p.t_capture_ns / 1e6
        if 0.0 <= latency_ms < 1e6:
            r.latencies.append(latency_ms)
        r.last_pred, r.pred_mono = p, now.mono
        if p.hallway_filtered is not None:
            if p.hallway_filtered != r.hallway:
                r.dirty.add("pose")
            r.hallway = p.hallway_filtered
        self._track(r, p.hallway_filtered, p.hallway_conf, now)
        return self.take()

    def on_status(self, robot: str, st: EdgeStatus, now: Now) -> list[Effect]:
        r = self._heard(robot, now)
        if r is None:
            return self.take()
        old = r.status
        r.status, r.status_mono = st, now.mono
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
            return self.take()
        if st.route_step is not None and st.route_step < len(m.steps) and st.route_step != m.step:
            m.step = st.route_step
            r.dirty.add("mission")
        if m.state == "dispatched" and st.mode in MOVING_MODES:
            self.set_state(r, "underway")
        return self.take()

    def on_event(self, event: Event, now: Now) -> list[Effect]:
        """An edge event, already persisted."""
        r = self._heard(event.robot, now)
        if r is None:
            return self.take()
        r.events += 1
        r.last_events.append(EventSummary(t=event.t_ns / 1e9, kind=event.kind, detail=event.detail,
                                          hallway=event.hallway))
        r.dirty.add("safety")
        m = r.mission
        active = m is not None and m.state in ACTIVE_STATES and event.mission in (None, m.id)
        kind = event.kind
        if kind == "turn_done" and event.hallway:
            r.hallway = event.hallway
            if r.odometry is not None and (r.entered is None or r.entered[0] != event.hallway):
                r.entered = (event.hallway, r.odometry)   # into the hallway it is in: a turn round in place
        if kind in ("intersection", "turn_start"):
            r.in_junction = True
        elif kind in ("turn_done", "mission_started", "arrived", "canceled"):
            r.in_junction = False
        if kind in ("intersection", "turn_start", "turn_done") and m is not None:
            m.off_count = 0
        if kind == "blocked":
            blocked.on_blocked(self, r, event, active, now)
            return self.take()
        if m is None or not active:
            return self.take()
        if kind in ("turn_done", "intersection", "turn_start", "mission_started") and m.state == "dispatched":
            self.set_state(r, "underway")
        if kind == "turn_done" and event.hallway:
            self._track(r, event.hallway, 1.0, now)
        elif kind == "arrived":
            m.step = len(m.steps) - 1
            self.set_state(r, "arrived", "")
        elif kind == "off_route" and m.state in ("dispatched", "underway") and not m.inflight:
            start = r.hallway or event.hallway  # the event's hallway is the step it expected
            if start:
                self.replan(r, m, start, "off_route event", now)
        elif kind == "estop":
            self.set_state(r, "failed", f"emergency stop on the robot: {event.detail}".strip(": "))
        elif kind == "collision":
            self.set_state(r, "failed", f"collision: {event.detail}".strip(": "))
        elif kind == "paused" and m.state in ("dispatched", "underway"):
            self.set_state(r, "paused", event.detail or "paused on the robot")
        elif kind == "resumed" and m.state == "paused" and not m.resume_on_alive:
            self.set_state(r, "underway", "")
        return self.take()

    def on_event_refused(self, robot: str, now: Now) -> list[Effect]:
        """An event the adapter did not persist: its robot is beyond ``max_robots``."""
        self._heard(robot, now)
        return self.take()

    def on_alive(self, robot: str, alive: bool, now: Now) -> list[Effect]:
        """The robot's liveliness token appeared (``alive``) or went."""
        if not alive and robot not in self.robots:
            return self.take()
        r = self._heard(robot, now)
        if r is None:
            return self.take()
        if r.alive == alive:
            return self.take()
        r.alive = alive
        r.dirty.add("health")
        m = r.mission
        if alive:
            r.alive_since = now.mono
            log.info("robot %s is online", robot)
            if m is not None and m.resume_on_alive and m.state == "paused":
                m.need_dispatch = True
            return self.take()
        log.warning("robot %s went offline", robot)
        if m is not None and m.state in ("planned", "dispatched", "underway"):
            m.resume_on_alive, m.offline_since = True, now.mono
            m.need_dispatch = False
            self.set_state(r, "paused", "robot offline")
        return self.take()

    def on_ack(self, token: str, ack: Ack | None, error: str, now: Now) -> list[Effect]:
        """The edge's answer to the ``Send`` with this token (None: none came, ``error`` says why)."""
        p = self.pending.pop(token, None)
        if p is not None:
            p.on_ack(ack, error, now)
        return self.take()

    def on_ack_done(self, token: str, now: Now) -> list[Effect]:
        """The query of this token is over (its Ack, if any, is before this in the input)."""
        p = self.pending.get(token)
        if p is not None:
            p.done_at = now.mono
        return self.take()

    # blocked hallways -------------------------------------------------------------
    def position(self, r: RobotState, hallway: int) -> float | None:
        """The fraction of ``hallway`` the robot is at, by odometry since it turned into it (None: unknown)."""
        return blocked.position(self.map, r.entered, r.odometry, hallway)

    def _expire_blocks(self, now: Now) -> None:
        for b in self.closed.expire(now.mono):
            log.info("hallway %d/%d no longer marked blocked (%s reported it)", b.hallway, b.reverse, b.robot)

    # progress and replanning ---------------------------------------------------
    def _track(self, r: RobotState, hallway: int | None, conf: float, now: Now) -> None:
        m = r.mission
        if m is None or hallway is None or m.inflight or m.state not in ("dispatched", "underway"):
            return
        if r.in_junction or (r.status is not None and r.status.mode != "following"):
            return  # only a robot following a hallway can be off its route
        if m.step > 0 and hallway == m.steps[m.step - 1].hallway:
            return  # the localisation filter still remembers the hallway just left
        odometry = r.odometry
        if m.step == 0 and hallway == self.map.directed[m.steps[0].hallway].reverse_id and \
                (odometry is None or m.agree_odom is None):
            return  # a route that begins by turning back: the robot turns round in place first
        remaining = [s.hallway for s in m.steps[m.step:]]
        if hallway in remaining:
            index = m.step + remaining.index(hallway)
            if index != m.step:
                m.step = index
                r.dirty.add("mission")
            m.off_count = 0
            m.agree_odom = odometry
            return
        rule = self.cfg.replan
        if conf < rule.confidence:
            return
        if odometry is not None and m.agree_odom is not None and odometry - m.agree_odom < rule.travel_m:
            return  # it has not driven since the localisation agreed: it is still where the route has it
        m.off_count += 1
        if m.off_count >= rule.persistence and now.mono - m.last_replan >= rule.cooldown_s:
            self.replan(r, m, hallway, f"off route: in hallway {hallway}", now)

    def replan(self, r: RobotState, m: Mission, start: int, why: str, now: Now, reply_to: Request | None = None,
               count: bool = True, show_reason: bool = False, fail_reason: str | None = None) -> None:
        """Plan ``m`` again from ``start`` to its destination and dispatch it (same mission id).

        From where in ``start`` the robot is if ``position`` knows it; from the reverse (turning round there)
        if ``start`` is a direction found blocked. ``show_reason``: ``why`` becomes the mission's reason;
        ``fail_reason``: the reason if no route is left (else "replan failed: ...")."""
        self._expire_blocks(now)
        start_at, round_first = self.position(r, start), self.closed.blocked_way(start)
        if round_first:
            start = self.map.directed[start].reverse_id
            start_at = None if start_at is None else 1.0 - start_at
        try:
            plan = planner.plan_route(self.map, start, m.dest, self.closed, start_at=start_at)
        except planner.PlanError as exc:
            on_the_edge = m.state in ("dispatched", "underway", "paused")
            self.set_state(r, "failed", fail_reason or f"replan failed: {exc}")
            if reply_to is not None:
                self.reply(reply_to, r.name, exc.code, str(exc), m)
            if on_the_edge and r.alive:   # the edge still drives the old route: it must stop, and know why
                self.send(r.name, "cancel", self._edge_cancelled(r.name, m.id), now)
            return
        log.info("%s: replanning mission %s (%s): %s%s", r.name, m.id, why,
                 "turn back, " if plan.turns_back or round_first else "", " ".join(map(str, plan.hallways)))
        m.steps, m.step, m.off_count, m.last_replan = plan.steps, 0, 0, now.mono
        m.dest_hallway, m.stop_at = plan.dest, plan.stop_at   # a place may now be reached the other way
        m.agree_odom = r.odometry  # planned from where it is
        if plan.start_at is not None and r.odometry is not None:   # where it is in step 0, turned round or not
            first = plan.steps[0].hallway
            r.entered = (first, r.odometry - plan.start_at * self.map.directed[first].length)
        if show_reason:
            m.reason = clip(why)
        if count:
            m.replans += 1
        r.dirty.add("mission")
        self.store.save_mission(m)
        self.dispatch(r, m, now, reply_to)

    @staticmethod
    def _edge_cancelled(robot: str, mission: str) -> OnAck:
        def done(ack: Ack | None, error: str, now: Now) -> None:
            if ack is None or not ack.accepted:
                log.warning("%s: the edge did not cancel failed mission %s: %s", robot, mission,
                            error or (ack.reason if ack else "no Ack"))
        return done

    def dispatch(self, r: RobotState, m: Mission, now: Now, reply_to: Request | None = None) -> None:
        """Send ``m``'s route (same mission id); the state follows the Ack."""
        m.inflight = True
        m.need_dispatch = False

        def done(ack: Ack | None, error: str, now: Now) -> None:
            m.inflight = False
            if r.mission is not m or m.state not in ACTIVE_STATES:
                if reply_to is not None:
                    self.reply(reply_to, r.name, "refused", "the mission was replaced before the edge answered", m)
                return
            if ack is not None and ack.accepted:
                m.resume_on_alive, m.offline_since = False, None
                if m.state in ("planned", "paused"):
                    self.set_state(r, "dispatched", "", wait=True)
                else:
                    self.store.save_mission(m, wait=reply_to is not None)
                if reply_to is not None:
                    self.reply(reply_to, r.name, "ok", "", m)
                return
            if ack is not None:
                self.set_state(r, "failed", f"the edge refused the route: {ack.reason}", wait=True)
                if reply_to is not None:
                    self.reply(reply_to, r.name, "refused", f"the edge refused the route: {ack.reason}", m)
                return
            if reply_to is not None:
                self.set_state(r, "failed", f"the edge did not acknowledge the route: {error}", wait=True)
                self.reply(reply_to, r.name, "timeout", f"robot {r.name} did not acknowledge the route: {error}", m)
                return
            log.warning("%s: route of mission %s not acknowledged (%s); retrying", r.name, m.id, error)
            m.need_dispatch, m.retry_at = True, now.mono + RETRY_S

        self.send(r.name, "route", done, now, mission=m.id, steps=m.steps)

    def send(self, robot: str, kind: str, on_ack: OnAck, now: Now, **fields: Any) -> None:
        """A ``Send`` of a ``kind`` command; ``on_ack`` runs on its Ack or when none comes in time."""
        token = uuid.uuid4().hex[:16]
        command = Command(robot=robot, kind=kind, id=token, map=self.map_hash if kind == "route" else None,
                          t_ns=int(now.wall * 1e9), sender="offboard", **fields)
        self.pending[token] = Pending(token, robot, command, on_ack, now.mono)
        self._out.append(Send(command))

    def set_state(self, r: RobotState, state: str, reason: str | None = None, wait: bool = False) -> None:
        m = r.mission
        if m is None:
            return
        if m.state != state:
            log.info("%s: mission %s %s -> %s%s", r.name, m.id, m.state, state, f" ({reason})" if reason else "")
            r.dirty.add("pose")   # a dashboard sees "arrived" (or "failed") with where the robot is then
        m.state = state
        if reason is not None:
            m.reason = clip(reason)
        if state not in ACTIVE_STATES:
            m.need_dispatch = m.resume_on_alive = False
        r.dirty.add("mission")
        self.store.save_mission(m, wait=wait)

    def reply(self, ctx: Request, robot: str, code: str, reason: str = "", m: Mission | None = None,
              detail: str = "") -> None:
        """A ``Reply`` to an operator's request; the request and its outcome go to the command log."""
        reply = MissionReply(robot=robot, ok=code == "ok", code=code, reason=clip(reason),
                             mission=m.id if m else None, state=m.state if m else None,
                             steps=m.steps if m else (), detail=detail[:4000])
        request = ctx.request
        if request is not None:
            args = {k: v for k, v in (("dest", request.dest), ("hallway", request.hallway)) if v is not None}
            self.store.add_command(robot, request.op, args, request.sender, code, reason)
        self._out.append(Reply(ctx, reply))

    # time passing ---------------------------------------------------------------------
    def tick(self, now: Now) -> list[Effect]:
        """Ack timeouts, link up/down, re-dispatch and offline failure, telemetry that is due."""
        for token, p in list(self.pending.items()):
            if (p.done_at is not None and now.mono - p.done_at > 0.05) or \
                    now.mono - p.started > self.cfg.dispatch_timeout_s + 2.0:
                del self.pending[token]
                p.on_ack(None, f"no Ack within {self.cfg.dispatch_timeout_s:g} s", now)
        self._expire_blocks(now)
        period = 1.0 / self.cfg.telemetry_hz
        for r in self.robots.values():
            link_up = r.status_mono is not None and now.mono - r.status_mono <= self.cfg.link_timeout_s
            if link_up != r.link_up:
                r.link_up = link_up
                r.link_changes += 1
                r.dirty.add("health")
            m = r.mission
            if m is not None and m.blocked_pending is not None and not m.inflight:
                hid, detail = m.blocked_pending
                m.blocked_pending = None
                if m.state in ("dispatched", "underway"):
                    blocked.go_round(self, r, m, hid, detail, now)
            if m is not None:
                # Wait for a status since it came back: only a status says whether the edge still runs the
                # mission (a prediction comes first, and mid-turn its hallway is not where the route goes).
                fresh_status = r.status_mono is not None and r.status_mono > r.alive_since
                if m.need_dispatch and not m.inflight and r.alive and now.mono >= m.retry_at and \
                        (fresh_status or now.mono - r.alive_since >= self.cfg.resume_wait_s):
                    self._resume_dispatch(r, m, now)
                elif m.resume_on_alive and m.offline_since is not None and m.state == "paused" \
                        and now.mono - m.offline_since > self.cfg.offline_fail_s:
                    self.set_state(r, "failed", f"robot offline for more than {self.cfg.offline_fail_s:g} s")
            if now.mono >= r.next_publish:
                # A new robot's first set goes out at once; its schedule then starts at a phase of its own,
                # so that robots that appear together (a fleet, a service restart) do not all publish in one
                # tick, ever after: 4 values for each of hundreds of robots at once stalled the loop.
                r.next_publish = now.mono + period * (_phase(r.name) if r.next_publish == 0.0 else 1.0)
                r.dirty.clear()
                kinds: Any = TELEMETRY_KINDS
            elif r.dirty:
                kinds, r.dirty = r.dirty, set()
            else:
                continue
            self._out.extend(Publish(r.name, kind, self.telemetry(r, kind, now)) for kind in kinds)
        if now.mono >= self._next_fleet:
            self._forget_silent(now)
            self._next_fleet = now.mono + 1.0 / self.cfg.fleet_hz
            self._out.append(PublishFleet(fleet_telemetry(self.robots.values(), self.map_hash,
                                                          self.unattributed_errors, now.wall, self.robots_refused,
                                                          self.closed.closures, self.closed.telemetry(now.mono))))
        return self.take()

    def _carry_on(self, r: RobotState, m: Mission, st: EdgeStatus, now: Now) -> None:
        """The edge still has ``m``: let it drive on (``resume`` if it holds); re-plan only if it will not."""
        m.need_dispatch, m.step = False, st.route_step or 0
        m.off_count, m.agree_odom = 0, r.odometry   # off route counts again only once it has driven on
        if st.mode in MOVING_MODES:   # it never stopped (link policy finish_hallway, or a short outage)
            self.set_state(r, "underway", "")
            return
        m.inflight = True

        def done(ack: Ack | None, error: str, now: Now) -> None:
            m.inflight = False
            if r.mission is not m or m.state not in ACTIVE_STATES:
                return
            if ack is not None and ack.accepted:
                self.set_state(r, "underway", "")
                return
            log.info("%s: the edge did not go on with %s (%s); planning it again", r.name, m.id,
                     error or (ack.reason if ack else "no Ack"))
            m.need_dispatch, m.retry_at, m.edge_declined = True, now.mono + RETRY_S, True   # next: re-plan

        log.info("%s: the edge still runs %s at step %d; telling it to go on", r.name, m.id, m.step)
        self.send(r.name, "resume", done, now)

    @staticmethod
    def _fresh_hallway(r: RobotState) -> int | None:
        """The robot's hallway if a prediction or status told it since the robot (re)appeared."""
        fresh = [t for t in (r.pred_mono, r.status_mono) if t is not None and t >= r.alive_since]
        return r.hallway if fresh else None

    def _resume_dispatch(self, r: RobotState, m: Mission, now: Now) -> None:
        """Send a restored or offline-paused mission again, from where the robot is.

        An edge that still runs this very mission knows best where it is -- in the middle of a turn the
        hallway it sees ahead is not the one the route leads to -- so it is told to go on, not re-planned."""
        st = r.status
        if st is not None and r.status_mono is not None and r.status_mono > r.alive_since and \
                st.mission == m.id and st.route_step is not None and st.route_step < len(m.steps) and \
                not m.edge_declined:
            self._carry_on(r, m, st, now)
            return
        hallway = self._fresh_hallway(r)
        if hallway is not None:
            self.replan(r, m, hallway, "resume after restart or reconnect", now, count=False)
        else:
            log.info("%s: no localisation yet; re-sending the remaining %d steps of %s", r.name,
                     len(m.steps) - m.step, m.id)
            m.steps, m.step = tuple(m.steps[m.step:]), 0
            self.dispatch(r, m, now)
