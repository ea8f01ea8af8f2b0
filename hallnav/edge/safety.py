"""The edge's safety rules: pure functions and small state machines, no I/O.

Every motion command passes through ``Safety.evaluate`` before the drive limits
and the drive; nothing here needs the offboard, a network or a clock of its own
(callers pass ``now`` in seconds). The rules (DESIGN.md, "Edge pipeline and
safety"):

* obstacle  -- protective stop when the free distance along the robot's swept
  corridor (width + margins) is below the stopping distance
  ``v²/(2a) + v·latency + margin``; a slow-down zone before it. Only forward
  motion is stopped: turning in place sweeps no new floor for a round robot,
  and is how the robot gets out of a corner.
* walkable  -- guide mode's second source for the same rule: where the walkable
  segmentation's floor ends and the detector's named obstacles stand. It adds
  stops and slow-downs; the driveable boundary stays the primary source.
* stale     -- no new prediction for ``stale_frames`` frame periods: full stop.
* estop     -- latched until an explicit ``reset``.
* link      -- offboard liveliness lost while moving: policy ``stop`` holds the
  robot until a ``resume`` (or a new route) once the link is back; ``finish_hallway`` lets the
  route executor finish the hallway and hold at its end.
* teleop    -- a teleop command lives ``teleop_timeout_s`` after its last fresh
  deadman; then it is a stop.

Each rule reports a ``Verdict``; ``Safety`` combines them (the most restrictive
wins) and turns every rule's transition into stop / clear events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.edge.config import SafetyConfig

OK, SLOW, STOP, ESTOP = "ok", "slow", "stop", "estop"
_SEVERITY = {OK: 0, SLOW: 1, STOP: 2, ESTOP: 3}


@dataclass(frozen=True)
class Verdict:
    """One rule's answer: the state, why, and what motion it still allows."""

    rule: str
    state: str = OK
    reason: str = ""
    v_limit: float = math.inf  # forward speed cap, m/s
    turn_allowed: bool = True  # may the robot still turn in place

    @property
    def stopping(self) -> bool:
        return self.state in (STOP, ESTOP)


# A rule with nothing to say answers the same every frame: one shared (frozen) verdict per rule.
_CLEAR = {rule: Verdict(rule) for rule in ("estop", "obstacle", "walkable", "link", "teleop", "stale")}


# --- geometry of the protective stop -----------------------------------------


def stopping_distance(v: float, cfg: SafetyConfig) -> float:
    """Distance the robot needs to stop from ``v``, plus the kept margin: v²/(2a) + v·latency + margin."""
    v = max(0.0, float(v))
    return v * v / (2.0 * cfg.decel_mps2) + v * cfg.latency_s + cfg.stop_margin_m


def max_safe_speed(free_m: float, cfg: SafetyConfig, extra_m: float = 0.0) -> float:
    """Largest v whose stopping distance plus ``extra_m`` fits in ``free_m`` (0 if none)."""
    room = free_m - cfg.stop_margin_m - extra_m
    if room <= 0:
        return 0.0
    a, lat = cfg.decel_mps2, cfg.latency_s
    return a * (-lat + math.sqrt(lat * lat + 2.0 * room / a))


def free_distance(points: np.ndarray, half_width: float, curvature: float = 0.0,
                  front_m: float = 0.0, max_range: float = 50.0) -> float:
    """Free travel (m) of the robot's front along its swept corridor.

    ``points`` are obstacle points (N, 2) in the robot frame (x forward, y
    left), e.g. the virtual laser scan; the corridor is ``half_width`` either
    side of the path, which is straight or an arc of ``curvature`` (1/m, + =
    left). ``front_m`` is how far the robot's front is ahead of its centre.
    Points outside the corridor, or more than half a circle along an arc, do
    not count.
    """
    return float(free_distances(points, half_width, (curvature,), front_m, max_range)[0])


def free_distances(points: np.ndarray, half_width: float, curvatures, front_m: float = 0.0,
                   max_range: float = 50.0) -> np.ndarray:
    """``free_distance`` for several paths through the same points: one free travel per curvature.

    The local planner checks every candidate heading's arc each frame; one
    (paths x points) pass costs about what a single path's call used to.
    """
    curv = np.asarray(curvatures, dtype=float).reshape(-1)
    out = np.full(curv.shape, float(max_range))
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if pts.size == 0:
        return out
    x, y = pts[:, 0], pts[:, 1]
    straight = np.abs(curv) < 1e-3
    if straight.any():
        inside = (np.abs(y) <= half_width) & (x > 0.0)
        if inside.any():
            out[straight] = max(0.0, min(max_range, float(np.min(x[inside])) - front_m))
    arc = ~straight
    if arc.any():
        radius = 1.0 / curv[arc, None]  # (paths, 1); the circle's centre is (0, radius)
        dy = np.ascontiguousarray(y) - radius
        # Within half_width of the circle: usually a few points per path, so the exact distance and
        # the angle are only worked out for those that pass a cheaper test on squared distances
        # (with a margin far beyond its rounding: it only picks the points to test).
        ring = np.abs(radius)
        margin = half_width + 1e-6 * (ring + 1.0)
        d2 = np.multiply(dy, dy, out=np.empty_like(dy))
        d2 += np.ascontiguousarray(x) ** 2
        candidate = np.less_equal(d2, (ring + margin) ** 2)
        candidate &= d2 >= np.maximum(ring - margin, 0.0) ** 2
        rows, cols = np.nonzero(candidate)
        r, dy, xs = radius[rows, 0], dy[rows, cols], x[cols]
        on = np.abs(np.hypot(xs, dy) - np.abs(r)) <= half_width
        rows, r, dy, xs = rows[on], r[on], dy[on], xs[on]
        # Angle travelled along the circle: to the left counter-clockwise from -pi/2, to the right
        # clockwise from +pi/2 (theta times -1, plus pi/2, is exactly pi/2 - theta).
        phi = np.mod(np.arctan2(dy, xs) * np.where(r > 0, 1.0, -1.0) + math.pi / 2.0, 2.0 * math.pi)
        ahead = phi < math.pi
        along = np.full(len(radius), np.inf)
        np.minimum.at(along, rows[ahead], np.abs(r[ahead]) * phi[ahead])
        out[arc] = [max_range if a == math.inf else max(0.0, min(max_range, a - front_m)) for a in along.tolist()]
    return out


# --- the rules ----------------------------------------------------------------


def obstacle_rule(free_m: float, v_now: float, cfg: SafetyConfig, v_max: float,
                  was_stopped: bool = False, hysteresis_m: float = 0.1, rule: str = "obstacle") -> Verdict:
    """Protective stop and slow-down zone from the free distance ahead.

    ``rule`` names the source: ``obstacle`` for the driveable boundary (with the obstacle memory),
    ``walkable`` for guide mode's second source, the walkable floor's end and the named obstacles.
    """
    need = stopping_distance(v_now, cfg) + (hysteresis_m if was_stopped else 0.0)
    what = "obstacle" if rule == "obstacle" else "walkable floor ends"
    if free_m < need:
        return Verdict(rule, STOP, f"{what}: free {free_m:.2f} m < stopping distance {need:.2f} m",
                       v_limit=0.0, turn_allowed=True)
    v_allow = max(cfg.creep_mps, max_safe_speed(free_m, cfg, cfg.slow_zone_m))
    if v_allow < v_max:
        return Verdict(rule, SLOW, f"slow: free {free_m:.2f} m" + ("" if rule == "obstacle" else f" ({what})"),
                       v_limit=v_allow)
    return _CLEAR[rule]


def stale_rule(now: float, last_prediction_at: float | None, period_s: float, cfg: SafetyConfig) -> Verdict:
    """Stop when no new prediction arrived for ``stale_frames`` frame periods."""
    limit = cfg.stale_frames * period_s
    if last_prediction_at is None:
        return Verdict("stale", STOP, "perception: no prediction yet", v_limit=0.0, turn_allowed=False)
    age = now - last_prediction_at
    if age > limit:
        return Verdict("stale", STOP, f"perception stale: no prediction for {age * 1000:.0f} ms "
                       f"(> {cfg.stale_frames:g} frames = {limit * 1000:.0f} ms)", v_limit=0.0, turn_allowed=False)
    return _CLEAR["stale"]


class EStopLatch:
    """An e-stop holds until ``reset``; a second e-stop keeps the first reason."""

    def __init__(self) -> None:
        self.active = False
        self.reason = ""

    def trigger(self, reason: str = "e-stop") -> bool:
        """Latch; True if this changed the state."""
        if self.active:
            return False
        self.active, self.reason = True, reason
        return True

    def reset(self) -> bool:
        """Release; True if it was latched."""
        was, self.active, self.reason = self.active, False, ""
        return was

    def verdict(self) -> Verdict:
        if self.active:
            return Verdict("estop", ESTOP, f"e-stop latched ({self.reason}); send reset", v_limit=0.0,
                           turn_allowed=False)
        return _CLEAR["estop"]


class LinkGuard:
    """The offboard link-loss policy.

    ``stop``: losing the offboard's liveliness while moving holds the robot;
    the hold ends with ``resume()`` once the link is back. ``finish_hallway``:
    no hold here -- the route executor is told to finish the current hallway
    and wait at its end (``wants_finish_hallway``).
    """

    def __init__(self, policy: str = "stop") -> None:
        self.policy = policy
        self.alive: bool | None = None  # None: never seen
        self.holding = False
        self.finish_requested = False

    def update(self, alive: bool, moving: bool) -> str | None:
        """Feed the liveliness state; returns 'link_lost' / 'link_restored' on a transition."""
        previous, self.alive = self.alive, alive
        if previous is None:
            return None if alive else None
        if previous and not alive:
            if moving:
                if self.policy == "stop":
                    self.holding = True
                else:
                    self.finish_requested = True
            return "link_lost"
        if not previous and alive:
            return "link_restored"
        return None

    def resume(self) -> tuple[bool, str]:
        """Release a hold; refused while the link is still down."""
        if self.alive is False:
            return False, "offboard link is down; resume once it is back"
        self.holding = False
        self.finish_requested = False
        return True, ""

    @property
    def wants_finish_hallway(self) -> bool:
        return self.finish_requested

    def verdict(self) -> Verdict:
        if self.holding:
            state = "down" if self.alive is False else "back"
            return Verdict("link", STOP, f"offboard link lost while moving (link {state}); waiting for resume",
                           v_limit=0.0, turn_allowed=False)
        return _CLEAR["link"]


class TeleopGate:
    """Teleop velocity that expires ``timeout_s`` after the last fresh deadman."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.command: tuple[float, float] | None = None
        self.fresh_at: float | None = None

    def update(self, v: float, w: float, deadman: bool, now: float) -> None:
        if deadman:
            self.command, self.fresh_at = (float(v), float(w)), now
        else:
            self.command, self.fresh_at = None, None

    def clear(self) -> None:
        self.command, self.fresh_at = None, None

    @property
    def engaged(self) -> bool:
        return self.command is not None

    def current(self, now: float) -> tuple[float, float] | None:
        """The live teleop command, or None when there is none or it expired."""
        if self.command is None or self.fresh_at is None:
            return None
        if now - self.fresh_at > self.timeout_s:
            return None
        return self.command

    def verdict(self, now: float) -> Verdict:
        if self.command is not None and self.current(now) is None:
            return Verdict("teleop", STOP, f"teleop: no fresh deadman for {self.timeout_s:g} s", v_limit=0.0,
                           turn_allowed=False)
        return _CLEAR["teleop"]


# --- combining ----------------------------------------------------------------


@dataclass(frozen=True)
class Decision:
    """The combined verdict that motion must obey this frame."""

    state: str
    reason: str
    v_limit: float
    turn_allowed: bool

    def apply(self, v: float, w: float) -> tuple[float, float]:
        """Clamp a command (v forward m/s, w rad/s) to this decision."""
        v = min(v, self.v_limit) if v > 0 else (0.0 if self.state in (STOP, ESTOP) else v)
        if not self.turn_allowed:
            w = 0.0
        return v, w


def combine(verdicts: list[Verdict]) -> Decision:
    worst = max(verdicts, key=lambda vd: _SEVERITY[vd.state])
    reasons = "; ".join(vd.reason for vd in verdicts if vd.state in (STOP, ESTOP)) or worst.reason
    return Decision(worst.state, reasons, min(vd.v_limit for vd in verdicts),
                    all(vd.turn_allowed for vd in verdicts))


class Safety:
    """All rules together; ``evaluate`` once per frame returns the decision and the events.

    Events are ``(kind, detail)`` pairs with kind from messages.EVENT_KINDS:
    ``safety_stop`` when a rule starts stopping, ``safety_clear`` when it
    stops stopping, ``estop`` when the latch trips.
    """

    def __init__(self, cfg: SafetyConfig, period_s: float, v_max: float, link_policy: str = "stop",
                 robot_length_m: float | None = None) -> None:
        self.cfg = cfg
        self.period_s = period_s
        self.v_max = v_max
        self.front_m = (cfg.robot_width_m if robot_length_m is None else robot_length_m) / 2.0
        self.estop = EStopLatch()
        self.link = LinkGuard(link_policy)
        self.teleop = TeleopGate(cfg.teleop_timeout_s)
        self._stopping: dict[str, str] = {}  # rule -> reason, for those currently stopping
        self.stops = 0
        self.last: Decision = Decision(OK, "", math.inf, True)

    def free_ahead(self, scan_xy: np.ndarray, v: float, w: float) -> float:
        """Free distance along the corridor the command (v, w) would sweep."""
        curvature = w / max(v, self.cfg.creep_mps)  # a turn in place sweeps no floor; creeping sweeps an arc
        return free_distance(scan_xy, self.cfg.corridor_half_width_m, curvature, self.front_m)

    def trigger_estop(self, reason: str) -> list[tuple[str, str]]:
        if self.estop.trigger(reason):
            return [("estop", reason)]
        return []

    def evaluate(self, now: float, free_m: float, v_now: float, last_prediction_at: float | None,
                 moving: bool, perception_needed: bool = True,
                 walkable_free_m: float | None = None) -> tuple[Decision, list[tuple[str, str]]]:
        """Combine every rule for this frame.

        ``moving``: the robot is executing motion (a route, teleop) -- the
        stale rule only reports (and events only fire) while something asks
        for motion, so an idle robot does not flood events.
        ``walkable_free_m``: guide mode's extra source, the free distance to where the walkable floor
        ends or a named obstacle stands (``free_ahead`` of ``guide.steps.obstacle_points``); it can only
        add a stop or a slow-down to the driveable boundary's, never lift one.
        """
        verdicts = [
            self.estop.verdict(),
            obstacle_rule(free_m, v_now, self.cfg, self.v_max, was_stopped="obstacle" in self._stopping),
            self.link.verdict(),
            self.teleop.verdict(now),
        ]
        if walkable_free_m is not None:
            verdicts.append(obstacle_rule(walkable_free_m, v_now, self.cfg, self.v_max,
                                          was_stopped="walkable" in self._stopping, rule="walkable"))
        if perception_needed:
            verdicts.append(stale_rule(now, last_prediction_at, self.period_s, self.cfg))
        events: list[tuple[str, str]] = []
        for vd in verdicts:
            stopping = vd.stopping and vd.rule != "estop"
            if vd.rule in ("obstacle", "walkable") and not moving:
                stopping = False  # an idle robot in front of a wall is not an event
            if vd.rule == "stale" and not moving:
                stopping = False
            if stopping and vd.rule not in self._stopping:
                self._stopping[vd.rule] = vd.reason
                self.stops += 1
                events.append(("safety_stop", vd.reason))
            elif not stopping and vd.rule in self._stopping:
                del self._stopping[vd.rule]
                events.append(("safety_clear", f"{vd.rule} clear"))
        self.last = combine(verdicts)
        return self.last, events

    @property
    def stopping_rules(self) -> list[str]:
        return sorted(self._stopping)
