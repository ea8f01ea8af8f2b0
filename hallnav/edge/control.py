"""Route execution. Pure: no I/O, no clock; the loop passes odometry and the filtered perception.

``RouteExecutor`` -- paper A §5's manoeuvre along a route of
``RouteStep(hallway, turn, stop_at)``: follow the hallway (local planning:
hallnav.edge.pursuit); on a filtered intersection detection drive toward the
goal a fixed distance (to the intersection centre; a U-turn at a dead end
turns where the end was seen), turn in place by the exit's own heading from
the map (so two exits of one turn class are told apart) until the filtered
localisation shows the next hallway, then follow it. A route whose first step
is the reverse of the hallway the robot is localised in starts with a turn in
place (turning back is shorter than driving to the end). A step with
``stop_at`` stops at ``stop_at × length`` along the hallway (entered at the
start intersection's centre after a turn; the first step's entry point is a
caller's estimate, 0 by default); a last step with ``stop_at`` None stops at
its end intersection detection. Pause, resume and cancel keep their meaning
mid-turn.

Where along the hallway the robot is comes from ``position``
(hallnav.edge.positioning.AlongFilter): odometry since the hallway was
entered, corrected by each end-marker detection and by the scene and WiFi
fixes the loop passes in ``ControlInputs`` -- so place arrival and the
expectation of a hallway's end use the fused estimate, and the odometry's
scale error learnt in one hallway counts in the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hallnav.edge.config import ControlConfig, PositioningConfig
from hallnav.edge.positioning import AlongFilter, AlongPose
from hallnav.shared.mapfile import Map, MapError

APPROACH_TOLERANCE_M = 0.2

IDLE, FOLLOW, APPROACH, TURN, HOLD, TURN_BACK = "idle", "follow", "approach", "turn", "hold", "turn_back"


@dataclass
class ControlInputs:
    """What the executor reads each frame."""

    hallway_filtered: int | None
    recent_confident: list[int]
    intersection: bool  # filtered detection this frame
    odometry_m: float  # cumulative distance travelled
    yaw_rad: float  # cumulative heading (unwrapped), from odometry
    scene: tuple[int, float, float, float] | None = None  # a scene fix: hallway, along_m, sigma_m, confidence
    wifi_xy: tuple[float, float] | None = None  # a WiFi position on the map


@dataclass
class Intent:
    """What the executor wants this frame; the loop turns ``follow`` into a planned (v, w)."""

    action: str  # "follow" | "turn" | "stop"
    w: float = 0.0  # for "turn"
    mode: str = "idle"  # EdgeStatus mode
    reason: str = ""
    events: list[tuple[str, str]] = field(default_factory=list)
    hold_yaw: float | None = None  # for "follow": steer to this odometry heading instead of the goal point
    v_limit: float | None = None  # for "follow": at most this speed
    goal_m: float | None = None  # for "follow": the local goal is no further than this (the intersection centre)
    prior_yaw: float | None = None  # for "follow": the map's heading of the hallway here (odometry frame)


@dataclass(frozen=True)
class Step:
    hallway: int
    turn: str
    stop_at: float | None


class RouteExecutor:
    """Runs one route at a time; see the module docstring."""

    FIRST_LEG_SIGMA_M = 1.0  # how well a caller's estimate of the start point is known
    TURN_SIGMA_M = 0.3  # where a turn leaves the robot: the intersection's centre, near enough
    POSE_MAX_SIGMA_M = 2.0  # a position less sure than this is not reported (the first leg, with no fix yet)

    def __init__(self, map_: Map, cfg: ControlConfig, positioning: PositioningConfig | None = None) -> None:
        self.map = map_
        self.cfg = cfg
        self.position = AlongFilter(map_, positioning or PositioningConfig())
        self._entered = False  # the filter is in the current step's hallway
        self._turned_into: tuple[int, float] | None = None  # the hallway last driven into, odometry at its start
        self._entry_sigma = self.TURN_SIGMA_M
        self._last_odom: float | None = None
        self.steps: list[Step] = []
        self.mission: str | None = None
        self.index = 0
        self.phase = IDLE
        self.paused = False
        self.hold_reason = ""
        self._entry_odom = 0.0
        self._approach_from = 0.0
        self._approach_m = 0.0
        self._turn_from_yaw = 0.0
        self._turn_sign = 1.0
        self._turn_expected = 0.0
        self._armed = False
        self._off_route_sent = False
        self._agree_odom = 0.0  # odometry when the localisation last said the step's hallway
        self._first_leg = False
        self._may_turn_back = False
        self._hold_yaw: float | None = None
        self._hold_then: str | None = None  # what follows a finish-hallway hold
        self._axis_yaw: float | None = None  # set by _enter_step for each step
        self._entry_yaw: float | None = None
        self.finish_hallway = False

    # -- commands ------------------------------------------------------------------

    def check(self, steps) -> str | None:
        """Why a route cannot be run on this map, or None."""
        if not steps:
            return "route has no steps"
        for i, st in enumerate(steps):
            if st.hallway not in self.map.directed:
                return f"step {i}: hallway {st.hallway} is not in map {self.map.name!r}"
            if i + 1 < len(steps):
                nxt = steps[i + 1].hallway
                succ = dict(self.map.successors(st.hallway))
                if nxt not in succ:
                    return f"step {i}: hallway {nxt} does not leave the end of hallway {st.hallway}"
                if st.turn not in ("none", succ[nxt]):
                    return f"step {i}: the turn from {st.hallway} to {nxt} is {succ[nxt]}, route says {st.turn}"
            if st.stop_at is not None and i + 1 < len(steps):
                return f"step {i}: stop_at is only allowed on the last step"
        return None

    def start(self, mission: str | None, steps, odometry_m: float, entry_s_m: float = 0.0,
              entry_sigma_m: float | None = None) -> list[tuple[str, str]]:
        """Begin a route; ``entry_s_m``: estimate of how far along the first hallway the robot is (``entry_sigma_m``
        its standard deviation; None: a caller's guess, or the whole hallway when ``entry_s_m`` is 0)."""
        problem = self.check(steps)
        if problem:
            raise ValueError(problem)
        self.steps = [Step(s.hallway, s.turn, s.stop_at) for s in steps]
        turned = self._turned_into
        if turned is not None and self.steps[0].hallway == self.map.directed[turned[0]].reverse_id:
            self._turned_into = None   # it turns back in that hallway: the odometry no longer measures along it
        self.mission = mission
        self.index = 0
        self.paused = False
        self.finish_hallway = False
        self._enter_step(odometry_m - entry_s_m)
        # With no estimate, the start is anywhere along the hallway: uniform over its length.
        length = self.map.directed[self.steps[0].hallway].length
        self._entry_sigma = self.FIRST_LEG_SIGMA_M if entry_s_m else max(self.FIRST_LEG_SIGMA_M, length / math.sqrt(12))
        if entry_sigma_m is not None:
            self._entry_sigma = entry_sigma_m
        self._first_leg = True  # armed by the first frame without an intersection (may start in a square)
        self._may_turn_back = True  # until the localisation first says where the robot is
        return [("mission_started", f"{len(self.steps)} steps from hallway {self.steps[0].hallway}")]

    def pause(self) -> bool:
        if self.phase == IDLE or self.paused:
            return False
        self.paused = True
        return True

    def resume(self) -> bool:
        """Resume after a pause or a finish-hallway hold."""
        if self.phase == IDLE:
            return False
        self.paused = False
        self.finish_hallway = False
        if self.phase == HOLD and self._hold_then == "approach":
            self.phase = APPROACH
            self._hold_then = None
        return True

    def cancel(self) -> bool:
        if self.phase == IDLE:
            return False
        self._finish()
        return True

    @property
    def active(self) -> bool:
        return self.phase != IDLE

    @property
    def current(self) -> Step | None:
        return self.steps[self.index] if self.phase != IDLE and self.index < len(self.steps) else None

    # -- the per-frame update ----------------------------------------------------------

    def update(self, inp: ControlInputs) -> Intent:
        if self.phase == IDLE:
            return Intent("stop", mode="idle")
        events: list[tuple[str, str]] = []
        step = self.steps[self.index]
        self._track_position(inp, step)
        if not inp.intersection:
            self._armed = self._armed or self._first_leg or self._travelled(inp) >= self.cfg.min_leg_m
        if self.paused:
            return Intent("stop", mode="stopped", reason="paused", events=events)
        if self.phase == HOLD:
            return Intent("stop", mode="stopped", reason=self.hold_reason, events=events)

        if self.phase == FOLLOW and self._may_turn_back and self.index == 0:
            self._check_turn_back(inp, step, events)
        if self.phase == TURN_BACK:
            return self._turning_back(inp, step, events)

        if self.phase == FOLLOW:
            # The hallway's axis in odometry terms: the robot's heading, smoothed, while it follows the hallway.
            self._axis_yaw = inp.yaw_rad if self._axis_yaw is None else 0.9 * self._axis_yaw + 0.1 * inp.yaw_rad
            self._check_off_route(inp, step, events)
            travelled = self._travelled(inp)
            last = self.index == len(self.steps) - 1
            if last and step.stop_at is not None and travelled >= step.stop_at * self._length(step):
                events.append(("arrived", f"hallway {step.hallway} at {step.stop_at:.2f}"))
                return self._arrive(events)
            detected = inp.intersection and self._armed and self._plausible_end(travelled, step)
            if not detected and self._overdue(travelled, step):
                detected = True
                events.append(("intersection", f"end of hallway {step.hallway} by odometry "
                                               f"({travelled:.1f} m since the turn, no detection)"))
            elif detected:
                events.append(("intersection", f"end of hallway {step.hallway}"))
                self.position.at_marker()
            if detected:
                if last:
                    where = "end" if step.stop_at is None else f"end (before stop_at {step.stop_at:.2f})"
                    events.append(("arrived", f"hallway {step.hallway} at its {where}"))
                    return self._arrive(events)
                self.phase = APPROACH
                self._approach_from = inp.odometry_m
                self._approach_m = self._approach_distance(step)[0]
                if self.finish_hallway:
                    self.phase, self._hold_then = HOLD, "approach"
                    self.hold_reason = "offboard link lost: finished the hallway, waiting for resume"
                    return Intent("stop", mode="stopped", reason=self.hold_reason, events=events)
            if self.phase == FOLLOW or self._approach_m > 0.0:
                return self._follow(inp, events)
            # else nothing to approach (a U-turn): the turn starts on this frame

        if self.phase == APPROACH:
            left = self._approach_m - (inp.odometry_m - self._approach_from)
            if left <= APPROACH_TOLERANCE_M:
                nxt = self.steps[self.index + 1]
                turn = self.map.turn_between(step.hallway, nxt.hallway)
                angle = self._turn_angle(step.hallway, nxt.hallway)  # signed, + = left
                events.append(("turn_start", f"{turn} ({math.degrees(angle):+.0f} deg) from hallway {step.hallway} "
                                             f"to {nxt.hallway}"))
                if abs(angle) < math.radians(self.cfg.straight_within_deg):
                    events.append(("turn_done", f"straight into hallway {nxt.hallway}"))
                    self._next_step(inp)
                    return self._follow(inp, events)
                self.phase = TURN
                self._turn_from_yaw = self._axis_yaw if self._axis_yaw is not None else inp.yaw_rad
                self._turn_sign = 1.0 if angle > 0 else -1.0
                self._turn_expected = abs(angle)
                return Intent("turn", w=self._turn_sign * self.cfg.turn_rate_radps, mode="turning", events=events)
            # Straight on along the hallway's axis, braking to stop at the intersection centre.
            return Intent("follow", mode="following", events=events, hold_yaw=self._axis_yaw,
                          v_limit=math.sqrt(2.0 * self.cfg.approach_decel_mps2 * left), goal_m=left)

        if self.phase == TURN:
            nxt = self.steps[self.index + 1]
            remaining = (self._turn_target() - inp.yaw_rad) * self._turn_sign
            turned = self._turn_expected - remaining
            recent = inp.recent_confident[-self.cfg.turn_confirm_frames:]
            confirmed = len(recent) == self.cfg.turn_confirm_frames and all(h == nxt.hallway for h in recent)
            done = None
            if confirmed and remaining <= math.radians(self.cfg.turn_confirm_window_deg):
                done = ""
            elif self.cfg.turn_by_odometry and remaining <= 0.0:
                done = " (by odometry; localisation to confirm)"
            if done is not None:
                events.append(("turn_done", f"into hallway {nxt.hallway} after {math.degrees(turned):.0f} deg{done}"))
                self._next_step(inp, self._turn_target(), self._approach_distance(step)[1])
                return self._follow(inp, events)
            if remaining < -math.pi:
                self.phase = HOLD
                self.hold_reason = f"turn: hallway {nxt.hallway} not recognised after {math.degrees(turned):.0f} deg"
                events.append(("fault", self.hold_reason))
                return Intent("stop", mode="stopped", reason=self.hold_reason, events=events)
            return Intent("turn", w=self._turn_sign * self.cfg.turn_rate_radps, mode="turning", events=events)

        return Intent("stop", mode="stopped", events=events)

    # -- helpers -------------------------------------------------------------------------

    def _check_turn_back(self, inp: ControlInputs, step: Step, events: list[tuple[str, str]]) -> None:
        """A route that starts in the reverse of the hallway the robot is in: turn round first."""
        if inp.hallway_filtered is None:
            if self._travelled(inp) > self.cfg.min_leg_m:
                self._may_turn_back = False  # it has driven off: the start was right
            return
        self._may_turn_back = False
        if inp.hallway_filtered != self.map.directed[step.hallway].reverse_id:
            return
        self.phase = TURN_BACK
        self._turn_from_yaw, self._turn_sign, self._turn_expected = inp.yaw_rad, 1.0, math.pi
        events.append(("turn_start", f"back: localised in hallway {inp.hallway_filtered}, the route starts "
                                     f"the other way in {step.hallway}"))

    def _turning_back(self, inp: ControlInputs, step: Step, events: list[tuple[str, str]]) -> Intent:
        remaining = (self._turn_target() - inp.yaw_rad) * self._turn_sign
        recent = inp.recent_confident[-self.cfg.turn_confirm_frames:]
        confirmed = len(recent) == self.cfg.turn_confirm_frames and all(h == step.hallway for h in recent)
        if (confirmed and remaining <= math.radians(self.cfg.turn_confirm_window_deg)) or remaining <= 0.0:
            events.append(("turn_done", f"back into hallway {step.hallway}"))
            self.phase = FOLLOW  # on the goal point: where along the hallway it is, odometry cannot say
            self._axis_yaw = None
            return self._follow(inp, events)
        return Intent("turn", w=self._turn_sign * self.cfg.turn_rate_radps, mode="turning", events=events)

    def _track_position(self, inp: ControlInputs, step: Step) -> None:
        """Advance the along-hallway estimate by this frame's odometry and fixes."""
        ds = 0.0 if self._last_odom is None else inp.odometry_m - self._last_odom
        self._last_odom = inp.odometry_m
        f = self.position
        if not self._entered:
            f.enter(step.hallway, inp.odometry_m - self._entry_odom, self._entry_sigma)
            self._entered = True
        else:
            f.predict(ds)
        if inp.scene is not None:
            f.scene(*inp.scene)
        if inp.wifi_xy is not None:
            f.wifi(inp.wifi_xy)

    def entry_into(self, hallway: int, odometry_m: float | None = None) -> tuple[float, float] | None:
        """(s, sigma) of the robot along ``hallway`` by the running route's estimate, where that is ``hallway``
        or its reverse, or by the odometry since the robot last drove into ``hallway`` from an intersection
        (None otherwise): a route that replaces this one -- a replan round a blocked hallway, which often starts
        by turning back, or one from where the localisation, late after a straight pass, put the robot --
        starts from where the robot is, not from the hallway's start."""
        pose = self.pose()
        if pose is not None:
            d = self.map.directed[pose.hallway]
            if hallway == pose.hallway:
                return pose.along_m, pose.sigma_m
            if hallway == d.reverse_id:
                return max(0.0, d.length - pose.along_m), pose.sigma_m
        if self._turned_into is not None and self._turned_into[0] == hallway and odometry_m is not None:
            along = odometry_m - self._turned_into[1]
            if 0.0 <= along <= self.map.directed[hallway].length:
                return along, self.TURN_SIGMA_M
        return None

    def pose(self) -> AlongPose | None:
        """The fused estimate while a route runs and it is known to ``POSE_MAX_SIGMA_M`` (None otherwise)."""
        pose = self.position.pose() if self.active and self._entered else None
        return pose if pose is not None and pose.sigma_m <= self.POSE_MAX_SIGMA_M else None

    def _enter_step(self, entry_odom: float) -> None:
        self._entered = False
        self._entry_sigma = self.TURN_SIGMA_M
        self.phase = FOLLOW
        self._axis_yaw = None
        self._entry_yaw = None
        self._entry_odom = entry_odom
        self._agree_odom = entry_odom
        self._armed = False
        self._off_route_sent = False

    def _next_step(self, inp: ControlInputs, hold_yaw: float | None = None, ahead_m: float = 0.0) -> None:
        """``ahead_m``: how far into the new hallway the robot already is (a U-turn short of the centre)."""
        self.index += 1
        self._first_leg = False
        self._enter_step(inp.odometry_m - ahead_m)
        self._turned_into = (self.steps[self.index].hallway, inp.odometry_m - ahead_m)
        self._hold_yaw = hold_yaw

    def _turn_target(self) -> float:
        """The odometry heading the map says the new hallway leaves in (from the old hallway's axis)."""
        return self._turn_from_yaw + self._turn_sign * self._turn_expected

    def _follow(self, inp: ControlInputs, events: list[tuple[str, str]]) -> Intent:
        """Follow the goal point -- except on the way out of an intersection after a turn.

        Inside the intersection square the view is of the square, not yet of a
        hallway, and a goal point there is unreliable (the simulator does not
        even label one). Until the robot has driven out of it, it holds the
        heading the turn ended on.
        """
        hold = None
        step = self.steps[self.index]
        if self._hold_yaw is not None:
            exit_m = self.map.intersection_radius(self.map.directed[step.hallway].start) + self.cfg.min_leg_m * 0.5
            if self._travelled(inp) < exit_m:
                hold = self._hold_yaw
            else:
                self._entry_yaw, self._hold_yaw = self._hold_yaw, None
        return Intent("follow", mode="following", events=events, hold_yaw=hold, prior_yaw=self._prior(inp, step))

    def _prior(self, inp: ControlInputs, step: Step) -> float | None:
        """Where the map says the hallway points here, in odometry terms (None where unknown).

        After a turn the robot knows the heading the hallway left the
        intersection in and how far along it it is, so the map's polyline
        gives the heading at this point, curves included. The goal point is
        blended with it: a goal prediction stuck at the image centre when the
        robot is off axis would otherwise never correct the heading.
        """
        if self._entry_yaw is None:
            return None
        d = self.map.directed[step.hallway]
        s = min(max(self._travelled(inp), 0.0), d.length)
        turn = math.remainder(d.heading_at(s) - d.start_heading, 2 * math.pi)
        return self._entry_yaw + turn

    def short_of_stop(self, odometry_m: float) -> float | None:
        """Metres still to go to the route's stop point while following its last step (None: no such stop)."""
        step = self.steps[-1] if self.steps else None
        if self.phase != FOLLOW or step is None or self.index != len(self.steps) - 1 or step.stop_at is None:
            return None
        return step.stop_at * self._length(step) - self._along(odometry_m)

    def next_manoeuvre(self, odometry_m: float) -> tuple[str, float] | None:
        """What comes next and how many metres ahead: the turn at this hallway's end (``left`` / ``right``
        / ``back`` / ``straight``) or ``arrive`` at the route's stop. While following, only where the
        position along the hallway is known (``pose``); while approaching the intersection, from the
        approach; None otherwise."""
        if self.phase not in (FOLLOW, APPROACH) or self.index >= len(self.steps):
            return None
        step = self.steps[self.index]
        if self.phase == APPROACH:
            to_end = self._approach_m - (odometry_m - self._approach_from)
        elif self.pose() is None:
            return None
        else:
            to_end = self._length(step) - self._along(odometry_m)
        if self.index == len(self.steps) - 1:
            stop = self.short_of_stop(odometry_m)
            return "arrive", max(0.0, stop if stop is not None else to_end)
        try:
            turn = self.map.turn_between(step.hallway, self.steps[self.index + 1].hallway)
        except MapError:   # a U-turn into the same hallway's other direction at a dead end
            turn = "back"
        return turn, max(0.0, to_end)

    def turn_short(self, odometry_m: float, why: str) -> list[tuple[str, str]]:
        """In the approach to an intersection centre with no way on: turn from here (the turn ends on the
        localisation; the square is where it is), not wait for the last metre. No events outside it."""
        if self.phase != APPROACH:
            return []
        left = self._approach_m - (odometry_m - self._approach_from)
        self._approach_m = odometry_m - self._approach_from
        return [("recovery", f"turning {left:.1f} m short of the intersection centre: {why}")]

    def arrive_short(self, odometry_m: float, why: str) -> list[tuple[str, str]]:
        """End the route this short of its stop point (within the stop tolerance, the way blocked)."""
        step, left = self.steps[-1], self.short_of_stop(odometry_m) or 0.0
        self._finish()
        return [("arrived", f"hallway {step.hallway}, {left:.2f} m short of {step.stop_at:.2f}: {why}")]

    def _arrive(self, events: list[tuple[str, str]]) -> Intent:
        self._finish()
        return Intent("stop", mode="idle", reason="arrived", events=events)

    def _finish(self) -> None:
        self.phase = IDLE
        self.paused = False
        self.finish_hallway = False
        self._hold_then = None

    def _travelled(self, inp: ControlInputs) -> float:
        return self._along(inp.odometry_m)

    def _along(self, odometry_m: float) -> float:
        """Metres along the current step's hallway: the fused estimate once it tracks this step."""
        if self._entered and self.position.cfg.fuse:
            return float(self.position.x[0])
        return odometry_m - self._entry_odom

    def _marker_m(self, step: Step) -> float:
        """Odometry from the start intersection's centre to the end marker of a step's hallway."""
        d = self.map.directed[step.hallway]
        return d.length - self.map.intersection_radius(d.end)

    def _plausible_end(self, travelled: float, step: Step) -> bool:
        """A detection this early after a turn is a false one: the map says the end is further."""
        if self._first_leg:
            return True  # where the robot started in its first hallway is unknown
        return travelled >= self.cfg.min_end_fraction * self._marker_m(step)

    def _overdue(self, travelled: float, step: Step) -> bool:
        """Well past where the map puts the end marker, and nothing detected: take odometry's word."""
        if self._first_leg or self.cfg.overdue_m is None:
            return False
        return travelled >= self._marker_m(step) + self.cfg.overdue_m

    def _length(self, step: Step) -> float:
        return self.map.directed[step.hallway].length

    def _approach_distance(self, step: Step) -> tuple[float, float]:
        """(metres to drive after the detection, metres into the next hallway the turn then ends).

        A U-turn back into the same hallway (at a dead end) needs no
        intersection centre: the robot turns in place where it saw the end,
        and after the turn it is already the skipped distance into the
        reversed hallway. Driving on to the centre of a dead end drives at its
        end wall, where a detection a little early leaves the robot stopped
        against the wall for good.
        """
        if self.cfg.approach_m is not None:
            nominal = self.cfg.approach_m
        else:
            end = self.map.directed[step.hallway].end
            nominal = max(0.0, self.map.intersection_radius(end) + self.cfg.approach_offset_m)
        if self.steps[self.index + 1].hallway == self.map.directed[step.hallway].reverse_id:
            return 0.0, nominal
        return nominal, 0.0

    def _turn_angle(self, from_id: int, to_id: int) -> float:
        """The signed turn (rad, + = left) from one hallway's end heading to the next one's start heading.

        The exit's own heading, not its class: two exits both "straight" (or both "left") of one
        junction are different angles, and the robot turns to the one the route names. A U-turn
        turns left, a full half turn."""
        if self.map.turn_between(from_id, to_id) == "back":
            return math.pi
        a = self.map.directed[from_id].end_heading
        b = self.map.directed[to_id].start_heading
        return math.atan2(math.sin(b - a), math.cos(b - a))

    def _check_off_route(self, inp: ControlInputs, step: Step, events: list[tuple[str, str]]) -> None:
        if inp.recent_confident and inp.recent_confident[-1] == step.hallway:
            self._agree_odom = max(self._agree_odom, inp.odometry_m)
        if self._off_route_sent or self._travelled(inp) < self.cfg.min_leg_m or \
                inp.odometry_m - self._agree_odom < self.cfg.off_route_travel_m:
            return
        run = inp.recent_confident[-2 * self.cfg.turn_confirm_frames:]
        if len(run) == 2 * self.cfg.turn_confirm_frames and len(set(run)) == 1 and run[0] != step.hallway:
            self._off_route_sent = True
            events.append(("off_route",
                           f"localised in hallway {run[0]}, route step {self.index} expects {step.hallway}"))
