"""The edge loop: one thread, one iteration per frame, no network code.

    frame = camera.read(timeout) -> perception -> filters + projection
          -> costmap -> commands -> route executor -> A* + pure pursuit -> safety -> limits -> drive
          -> guide (steps, announcements, voice; guide mode only)
          -> publish (prediction, status, events)

``EdgeLoop.step()`` runs one iteration; the node (hallnav.edge.node) wraps it
with Zenoh and systemd, the closed-loop evaluation calls it directly. Work
that arrives from elsewhere -- commands, offboard liveliness -- comes in
through ``submit_command`` / ``set_offboard_alive``, which only enqueue; the
loop drains the queue once per iteration, right before control, so a command
takes effect on the next motion command that leaves the process.

Two clocks: in lockstep (sim) the loop's clock is simulated time, advanced by
``sim.dt`` per frame, so a run is deterministic and CPU-speed independent; in
real time it is ``time.monotonic``.
"""

from __future__ import annotations

import collections
import logging
import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hallnav.edge.config import EdgeConfig
from hallnav.edge.control import ControlInputs, Intent, RouteExecutor
from hallnav.edge.drive import Drive, VelocityLimiter
from hallnav.edge.guide.stage import GuideStage
from hallnav.edge.guide.steps import obstacle_points
from hallnav.edge.memory import ObstacleMemory
from hallnav.edge.perception import InferenceWorker, Perceived, PerceptionPipeline
from hallnav.edge.pursuit import LocalController
from hallnav.edge.safety import ESTOP, STOP, Safety
from hallnav.edge.timing import LoopTimer
from hallnav.shared import messages as M
from hallnav.shared.mapfile import Map

log = logging.getLogger(__name__)
RECENT_EVENTS = 1000   # events the edge can send again to a mission service that missed them


class Outbox(Protocol):
    """Where the loop's messages go (Zenoh publishers in the node, lists in tests)."""

    def prediction(self, msg: M.Prediction) -> None: ...
    def status(self, msg: M.EdgeStatus) -> None: ...
    def event(self, msg: M.Event) -> None: ...
    def guide(self, msg: M.GuideSteps) -> None: ...
    def announce(self, msg: M.Announcement) -> None: ...


class FixSource(Protocol):
    """Positioning fixes beyond odometry (hallnav.edge.positioning): a scene block and a WiFi position."""

    def fixes(self, rgb: np.ndarray, now: float) -> tuple[tuple[int, float, float, float] | None,
                                                         tuple[float, float] | None]: ...


class ListOutbox:
    """An outbox that keeps everything (evaluation, tests)."""

    def __init__(self, keep_predictions: bool = False) -> None:
        self.keep_predictions = keep_predictions
        self.predictions: list[M.Prediction] = []
        self.statuses: list[M.EdgeStatus] = []
        self.events: list[M.Event] = []
        self.guides: list[M.GuideSteps] = []
        self.announcements: list[M.Announcement] = []

    def prediction(self, msg: M.Prediction) -> None:
        if self.keep_predictions:
            self.predictions.append(msg)

    def status(self, msg: M.EdgeStatus) -> None:
        self.statuses.append(msg)

    def event(self, msg: M.Event) -> None:
        self.events.append(msg)

    def guide(self, msg: M.GuideSteps) -> None:
        if self.keep_predictions:
            self.guides.append(msg)

    def announce(self, msg: M.Announcement) -> None:
        self.announcements.append(msg)


@dataclass
class IterationResult:
    """What one iteration did; the evaluation and tests read it."""

    t: float
    frame: bool
    perceived: Perceived | None
    v: float
    w: float
    mode: str
    safety: str
    reason: str
    events: list[tuple[str, str]] = field(default_factory=list)
    collision: str | None = None
    stages_ms: dict = field(default_factory=dict)


class EdgeLoop:
    """The per-frame pipeline; see the module docstring."""

    def __init__(self, cfg: EdgeConfig, map_: Map, camera, source, drive: Drive, outbox: Outbox,
                 lockstep: bool = False, model_hash: str = "none", recorder=None,
                 on_iteration: Callable[[], object] | None = None, inline_inference: bool | None = None,
                 fix_source: FixSource | None = None, voice=None) -> None:
        self.cfg = cfg
        self.map = map_
        self.map_hash = map_.hash
        self.model_hash = (model_hash or "none")[:16]
        self.camera = camera
        self.source = source
        self.drive = drive
        self.outbox = outbox
        self.lockstep = lockstep
        self.recorder = recorder
        self.on_iteration = on_iteration
        self.fix_source = fix_source
        self._fixes: tuple = (None, None)
        self.robot = cfg.robot
        self.period_s = cfg.sim.dt if lockstep else cfg.loop.period_s
        self.dt = cfg.sim.dt
        self.timer = LoopTimer(deadline_s=(cfg.loop.deadline_ms / 1000.0) if cfg.loop.deadline_ms else
                               (None if lockstep else cfg.loop.period_s))
        pc = cfg.perception
        self.pipeline = PerceptionPipeline(cfg.geometry.model(), pc.confidence, pc.window,
                                           pc.intersection_threshold, pc.intersection_frames, guide=cfg.guide.enabled)
        self.safety = Safety(cfg.safety, self.period_s, cfg.drive.max_speed_mps, cfg.offboard_link_policy)
        self.local = LocalController(cfg.planner, cfg.control, cfg.safety)
        self.executor = RouteExecutor(map_, cfg.control, cfg.positioning)
        self.limiter = VelocityLimiter(cfg.drive)
        self.memory = ObstacleMemory(cfg.geometry.model(), persist_s=cfg.perception.persist_frames * self.period_s,
                                     near_unseen_m=cfg.perception.near_unseen_m,
                                     near_unseen_s=cfg.perception.near_unseen_s,
                                     radius_m=cfg.planner.costmap_size_m / 2.0, cell_m=cfg.planner.resolution_m)
        self.obstacles = np.zeros((0, 2))
        self.guide = GuideStage(cfg.guide, cfg.robot, map_, cfg.geometry.forward_offset_m, voice) \
            if cfg.guide.enabled else None
        self.walking_mps = cfg.guide.walking_speed_mps if cfg.guide.enabled else math.inf
        self.guide_safety = cfg.guide.enabled and cfg.guide.safety_source
        self.guide_points: np.ndarray | None = None   # safety's second source (guide mode), robot frame
        # Inline: inference on the loop thread (lockstep, benchmark). Otherwise a
        # worker thread, so a hung model is a stale-perception stop, not a hung loop.
        self.inline = lockstep if inline_inference is None else inline_inference
        self.worker = None if self.inline else InferenceWorker(source)
        self.commands: queue.Queue = queue.Queue()
        self.sim_time = 0.0
        self.last: Perceived | None = None
        self.last_prediction_at: float | None = None
        self.seq = 0
        self.event_seq = 0
        self.boot = time.time_ns()                           # names this run in every event
        self.recent_events: collections.deque[M.Event] = collections.deque(maxlen=RECENT_EVENTS)
        self.mode = "idle"
        self.v = 0.0
        self.w = 0.0
        self.drops = 0
        self.decode_errors = 0
        self.e2e_ms = 0.0
        self._last_send: float | None = None
        self._last_status_at = -math.inf
        self._last_status_key: tuple[str, str, int | None, str | None] | None = None
        self._last_intent: Intent = Intent("stop")
        self.collisions = 0
        self.iterations = 0
        self._touching = False
        self.perception_errors = 0

    # -- inputs from other threads (enqueue only) ------------------------------------

    def submit_command(self, cmd: M.Command, reply: Callable[[M.Ack], None] | None = None) -> None:
        self.commands.put(("cmd", cmd, reply))

    def set_offboard_alive(self, alive: bool) -> None:
        self.commands.put(("link", alive, None))

    # -- the clock -------------------------------------------------------------------------

    def now(self) -> float:
        return self.sim_time if self.lockstep else time.monotonic()

    # -- one iteration ---------------------------------------------------------------------------

    def step(self) -> IterationResult:
        timer = self.timer
        events: list[tuple[str, str]] = []
        with timer.stage("capture"):
            frame = self.camera.read(timeout=60.0 if self.lockstep else self.period_s)
        perceived = None
        with timer.stage("inference"):
            got = self._infer(frame)
        with timer.stage("filters"):
            if got is not None:
                pframe, raw, infer_ms = got
                self.seq += 1
                perceived = self.pipeline.process(raw, self.seq, pframe.t_capture_ns, infer_ms, self.now())
                self.last = perceived
                self.last_prediction_at = perceived.at
                self.obstacles = self.memory.update(perceived.at, self.drive.pose, perceived.scan.obstacles)
                self.local.observe(self.drive.pose, self.obstacles, perceived.scan.xy)
                if self.guide_safety:
                    self.guide_points = obstacle_points(perceived.walkable_xy, perceived.objects,
                                                        self.pipeline.projector.max_range_m)
                timer.add("convert", pframe.convert_ms)
        if got is not None and self.fix_source is not None:
            with timer.stage("positioning"):
                self._fixes = self.fix_source.fixes(got[0].rgb, self.now())
        if perceived is not None:
            with timer.stage("publish"):  # first, so subscribers see it before control has run
                self._publish_prediction(perceived)
                self.drive.observe(perceived.scan, perceived.t_capture_ns, self.pipeline.projector.max_range_m)
        with timer.stage("control"):
            events += self._drain_commands()
            v, w, intent, decision, control_events = self._control()
            events += control_events
            feedback = self._drive(v, w)
            touching = feedback is not None and feedback.collision
            if touching and not self._touching:  # one event per contact, not one per frame of it
                self.collisions += 1
                events.append(("collision", f"hit {feedback.what or 'something'}"))
            self._touching = touching
        if self.guide is not None:
            with timer.stage("guide"):
                guide, said = self.guide.frame(self.now(), perceived, self.obstacles, decision, self._moving(),
                                               events, self.executor, self.drive.odometry_m)
                if guide is not None:
                    self.outbox.guide(guide)
                for line in said:
                    self.outbox.announce(line)
        with timer.stage("publish"):
            if perceived is not None:
                self.e2e_ms = (time.time_ns() - perceived.t_capture_ns) / 1e6
            for kind, detail in events:
                self._event(kind, detail)
            self._maybe_status()
        if self.recorder is not None and got is not None:
            self.recorder.add(got[0], perceived, (self.v, self.w), self.mode)
            record_pose = getattr(self.recorder, "pose", None)   # --record-mcap: the odometry pose too
            if record_pose is not None:
                record_pose(got[0].t_capture_ns, *self.drive.pose)
        if self.on_iteration is not None:
            self.on_iteration()
        stages = timer.end_iteration()
        if self.lockstep:
            self.sim_time += self.dt
        self.iterations += 1
        return IterationResult(self.now(), frame is not None, perceived, self.v, self.w, self.mode,
                               decision.state, decision.reason, events,
                               feedback.what if feedback is not None and feedback.collision else None, stages)

    def _infer(self, frame):
        if self.inline:
            if frame is None:
                return None
            try:
                raw, ms = self.source.infer(frame)
            except Exception as exc:  # a bad frame is a missing prediction: the stale rule takes it from here
                self._perception_errors(self.perception_errors + 1, f"{type(exc).__name__}: {exc}")
                return None
            self.timer.add("infer_model", ms)
            return frame, raw, ms
        if frame is not None and not self.worker.offer(frame):
            self.drops += 1
        got = self.worker.poll(self.period_s if self.worker.busy else 0.0)
        if got is not None:
            self.timer.add("infer_model", got[2])
        elif self.worker.errors > self.perception_errors:
            self._perception_errors(self.worker.errors, str(self.worker.last_error))
        return got

    def _perception_errors(self, count: int, what: str) -> None:
        """Count failed inferences; a fault event for the 1st, the 10th and every 100th, not one per frame."""
        self.perception_errors = count
        if count in (1, 10) or count % 100 == 0:
            self._event("fault", f"perception error #{count}: {what}"[:500])

    # -- commands -------------------------------------------------------------------------------------

    def _drain_commands(self) -> list[tuple[str, str]]:
        events: list[tuple[str, str]] = []
        while True:
            try:
                kind, item, reply = self.commands.get_nowait()
            except queue.Empty:
                return events
            if kind == "link":
                change = self.safety.link.update(bool(item), self._moving())
                if change:
                    events.append((change, "offboard liveliness " + ("lost" if change == "link_lost" else "back")))
                if self.safety.link.wants_finish_hallway and self.executor.active:
                    self.executor.finish_hallway = True
                continue
            accepted, reason, cmd_events = self._handle(item)
            events += cmd_events
            if reply is not None:
                try:
                    reply(M.Ack(robot=self.robot, id=item.id, accepted=accepted, reason=reason[:300],
                                mode=self._mode_now()))
                except Exception as exc:  # a vanished querier must not stop the loop
                    log.warning("cannot reply to command %s: %s", item.id, exc)

    def _handle(self, cmd: M.Command) -> tuple[bool, str, list[tuple[str, str]]]:
        if cmd.robot != self.robot:
            return False, f"command for robot {cmd.robot!r}, this is {self.robot!r}", []
        ex, sf = self.executor, self.safety
        kind = cmd.kind
        if kind == "estop":
            events = sf.trigger_estop(f"e-stop from {cmd.sender or 'operator'}")
            sf.teleop.clear()
            self.limiter.halt()
            self.drive.stop()
            return True, "", events
        if kind == "reset":
            was = sf.estop.reset()
            if was and ex.active:
                ex.pause()  # the route waits for an explicit resume after an e-stop
            return True, "" if was else "not e-stopped", ([("safety_clear", "e-stop reset")] if was else [])
        if kind == "route":
            if sf.estop.active:
                return False, "e-stopped: send reset first", []
            if cmd.map is not None and cmd.map != self.map_hash:
                return False, f"route planned on map {cmd.map}, this robot runs map {self.map_hash}", []
            problem = ex.check(cmd.steps)
            if problem:
                return False, problem, []
            events = []
            entry = ex.entry_into(cmd.steps[0].hallway, self.drive.odometry_m) if ex.active else None
            if ex.active:
                events.append(("canceled", f"mission {ex.mission} replaced by {cmd.mission}"))
            events += ex.start(cmd.mission, cmd.steps, self.drive.odometry_m, *(entry or ()))
            sf.teleop.clear()
            if sf.link.holding:
                sf.link.resume()   # a route sent after the link came back is the offboard's decision to go on
            return True, "", events
        if kind in ("pause", "stop"):
            sf.teleop.clear()
            if ex.pause():
                return True, "", [("paused", f"{kind} from {cmd.sender or 'operator'}")]
            return True, "no route running" if kind == "stop" else "already paused or idle", []
        if kind == "resume":
            if sf.estop.active:
                return False, "e-stopped: send reset first", []
            held = sf.link.holding
            ok, why = sf.link.resume()
            if not ok:
                return False, why, []
            if ex.resume():
                return True, "", [("resumed", f"step {ex.index}")]
            if held:   # only the link-loss hold stood in the way: the route goes on where it was
                return True, "", [("resumed", f"offboard link back; step {ex.index}")]
            return False, "no route to resume", []
        if kind == "cancel":
            sf.teleop.clear()
            if ex.cancel():
                return True, "", [("canceled", f"by {cmd.sender or 'operator'}")]
            return False, "no route to cancel", []
        if kind in ("mute", "unmute"):
            if self.guide is None:
                return False, "guide mode is off (edge.guide.enabled: false): nothing speaks", []
            self.guide.set_muted(kind == "mute")
            return True, "", []
        if kind == "teleop":
            if sf.estop.active:
                return False, "e-stopped: send reset first", []
            if ex.active and not ex.paused:
                ex.pause()
            sf.teleop.update(min(cmd.teleop_v, self.walking_mps), cmd.teleop_w, cmd.deadman, self.now())
            return True, "" if cmd.deadman else "deadman released: stopping", []
        return False, f"unknown command kind {kind!r}", []

    # -- control -----------------------------------------------------------------------------------------

    def _moving(self) -> bool:
        ex = self.executor
        route_moving = ex.active and not ex.paused and ex.phase != "hold"
        return route_moving or self.safety.teleop.engaged

    def _control(self):
        now = self.now()
        p = self.last
        loc = self.pipeline.localisation
        inp = ControlInputs(
            hallway_filtered=loc.filtered,
            recent_confident=loc.recent(max(2 * self.cfg.control.turn_confirm_frames, 1)),
            intersection=bool(p is not None and p.intersection_detected and p.at == self.last_prediction_at
                              and self._fresh(now)),
            odometry_m=self.drive.odometry_m,
            yaw_rad=self.drive.yaw_rad,
            scene=self._fixes[0],
            wifi_xy=self._fixes[1],
        )
        self._fixes = (None, None)   # each fix counts once
        teleop = self.safety.teleop.current(now)
        reason = ""
        events: list[tuple[str, str]] = []
        if teleop is not None:
            intent = Intent("teleop", mode="teleop")
            v, w = teleop
        else:
            intent = self.executor.update(inp)
            if intent.action == "follow" and p is not None:
                bearing = p.goal_bearing
                if intent.hold_yaw is not None:
                    bearing = math.remainder(intent.hold_yaw - self.drive.yaw_rad, 2 * math.pi)
                elif intent.prior_yaw is not None:
                    prior = math.remainder(intent.prior_yaw - self.drive.yaw_rad, 2 * math.pi)
                    g = self.cfg.control.goal_weight
                    bearing = g * p.goal_bearing + (1.0 - g) * prior
                motion = self.local.follow(now, self.drive.pose, bearing,
                                           min(self.cfg.control.cruise_mps, intent.v_limit or math.inf,
                                               self.walking_mps),
                                           self.limiter.v, intent.goal_m, self.obstacles)
                v, w, reason = motion.v, motion.w, motion.reason
                events += motion.events
                left = self.executor.short_of_stop(self.drive.odometry_m)
                if motion.state != "tracking" and motion.state != "rotating" and left is not None \
                        and left <= self.cfg.control.stop_tolerance_m:
                    events += self.executor.arrive_short(self.drive.odometry_m, "no path to the stop point")
                    v, w, reason = 0.0, 0.0, ""
                    self.local.reset()
                elif motion.state in ("looking", "blocked"):   # waited in vain on the way to an intersection
                    turn = self.executor.turn_short(self.drive.odometry_m, "no path there")
                    if turn:
                        events += turn
                        v, w, reason = 0.0, 0.0, ""
                        self.local.reset()
                self.timer.add("plan", motion.plan_ms)
            else:
                v, w = (0.0, intent.w) if intent.action == "turn" else (0.0, 0.0)
                self.local.reset()
            reason = reason or intent.reason
        if teleop is not None:
            self.local.reset()
        # The last gate: every command -- path tracking, recovery turns, intersection turns, teleop --
        # passes the safety rules here, then the velocity limiter in _drive; nothing is computed after.
        free = self.safety.free_ahead(self.obstacles, v, w)
        walkable = None if self.guide_points is None else self.safety.free_ahead(self.guide_points, v, w)
        decision, safety_events = self.safety.evaluate(now, free, self.limiter.v, self.last_prediction_at,
                                                       moving=self._moving(), walkable_free_m=walkable)
        v, w = decision.apply(v, w)
        self._last_intent = intent
        mode = intent.mode
        if self.safety.estop.active:
            mode = "estop"
        elif decision.state == STOP and intent.action != "stop" and v == 0.0 and w == 0.0:
            mode = "stopped"
        elif reason.startswith("blocked") and v == 0.0 and w == 0.0:
            mode = "stopped"
        self.mode = mode
        self._reason = decision.reason if decision.state in (STOP, ESTOP) else (reason or decision.reason)
        return v, w, intent, decision, intent.events + events + safety_events

    def _fresh(self, now: float) -> bool:
        return (self.last_prediction_at is not None
                and now - self.last_prediction_at <= self.safety.cfg.stale_frames * self.period_s)

    def _drive(self, v: float, w: float):
        if self.lockstep:
            dt = self.dt
        else:
            t = time.monotonic()
            dt = 0.0 if self._last_send is None else min(t - self._last_send, 0.5)
            self._last_send = t
        if self.safety.estop.active:
            self.limiter.halt()
            self.v, self.w = 0.0, 0.0
        else:
            self.v, self.w = self.limiter.limit(v, w, dt)
        return self.drive.send(self.v, self.w, dt)

    def _mode_now(self) -> str:
        if self.safety.estop.active:
            return "estop"
        return self.mode

    # -- publishing --------------------------------------------------------------------------------------------

    def _publish_prediction(self, p: Perceived) -> None:
        msg = M.Prediction(robot=self.robot, seq=p.seq, t_capture_ns=p.t_capture_ns, hallway=min(p.hallway, 63),
                           hallway_conf=p.hallway_conf, hallway_filtered=p.hallway_filtered,
                           driveable=M.Prediction.encode_driveable(p.driveable), intersection=p.intersection,
                           goal=(float(p.goal[0]), float(p.goal[1])), infer_ms=min(p.infer_ms, 1e6),
                           model=self.model_hash, map=self.map_hash)
        self.outbox.prediction(msg)

    def _event(self, kind: str, detail: str) -> None:
        self.event_seq += 1
        step = self.executor.current
        msg = M.Event(robot=self.robot, t_ns=time.time_ns(), kind=kind, detail=M.clip(detail),
                      mission=self.executor.mission, hallway=step.hallway if step else None, seq=self.event_seq,
                      boot=self.boot)
        self.recent_events.append(msg)
        if kind in ("safety_stop", "estop", "fault", "collision", "link_lost"):
            log.warning("%s: %s", kind, detail)
        else:
            log.info("%s: %s", kind, detail)
        self.outbox.event(msg)

    def status_message(self) -> M.EdgeStatus:
        ex = self.executor
        d = self.safety.last
        return M.EdgeStatus(
            robot=self.robot, t_ns=time.time_ns(), mode=self._mode_now(), safety=d.state,
            safety_reason=(getattr(self, "_reason", "") or "")[:200], v_cmd=float(min(max(self.v, -10), 10)),
            w_cmd=float(min(max(self.w, -20), 20)), mission=ex.mission if ex.active else None,
            route_step=ex.index if ex.active else None, hallway=self.pipeline.localisation.filtered,
            frame_hz=min(self.timer.rate_hz(), 1e4), infer_ms=min(self.last.infer_ms if self.last else 0.0, 1e6),
            e2e_ms=min(max(self.e2e_ms, 0.0), 1e6), drops=self.drops, map=self.map_hash, model=self.model_hash,
            odometry_m=max(0.0, float(self.drive.odometry_m)), bad_commands=self.decode_errors,
            **self._along_fields())

    def _along_fields(self) -> dict:
        pose = self.executor.pose()
        if pose is None:
            return {}
        return {"along_hallway": pose.hallway, "along_m": min(pose.along_m, 1e4),
                "along_sigma_m": min(pose.sigma_m, 1e4)}

    def _maybe_status(self, force: bool = False) -> None:
        now = time.monotonic()
        key = (self._mode_now(), self.safety.last.state, self.executor.index if self.executor.active else None,
               self.executor.mission)
        if force or key != self._last_status_key or now - self._last_status_at >= 1.0 / self.cfg.loop.status_hz:
            self._last_status_key = key
            self._last_status_at = now
            self.outbox.status(self.status_message())

    def publish_status(self) -> None:
        self._maybe_status(force=True)

    def halt(self) -> None:
        """Stop the robot now (shutdown): zero the limiter and command zero."""
        self.limiter.halt()
        self.v = self.w = 0.0
        try:
            self.drive.stop()
        except Exception as exc:
            log.warning("drive stop failed: %s", exc)

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
        if self.guide is not None:
            self.guide.close()
