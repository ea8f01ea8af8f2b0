"""The JSON telemetry the mission service publishes for dashboards (pure).

Each class is one key's schema (docs/telemetry.md has the same table):

    hallnav/<r>/telemetry/pose     PoseTelemetry
    hallnav/<r>/telemetry/mission  MissionTelemetry
    hallnav/<r>/telemetry/safety   SafetyTelemetry
    hallnav/<r>/telemetry/health   HealthTelemetry
    hallnav/fleet/telemetry        FleetTelemetry (one FleetEntry per robot, the closed and
                                   blocked hallways: a BlockedHallway each)

They use the shared message machinery, so a dashboard written in Python can
decode them strictly with ``PoseTelemetry.from_json(payload)``; any other
client just reads the JSON (encoding ``application/json``). Times ``t`` are
Unix seconds (float) of the moment the service produced the value.

``robot_telemetry`` and ``fleet_telemetry`` build the values from the mission
service's per-robot state (``state.RobotState``), with the clock passed in.
"""

from __future__ import annotations

import bisect
import collections
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from hallnav.shared.messages import (
    MODES,
    SAFETY_STATES,
    SCHEMA_VERSION,
    TEXT_MAX,
    Bool,
    Float,
    Int,
    ListOf,
    Message,
    Nested,
    Optional,
    Pair,
    Robot,
    RouteStep,
    Str,
    checked,
)

if TYPE_CHECKING:
    from hallnav.offboard.state import RobotState
    from hallnav.shared.mapfile import Map

MISSION_STATES = ("idle", "planned", "dispatched", "underway", "paused", "arrived", "canceled", "failed")
ACTIVE_STATES = ("planned", "dispatched", "underway", "paused")
LINK_STATES = ("up", "down")
POSE_SOURCES = ("fused", "odometry", "none")
UNKNOWN = "unknown"


def Counts(max_len: int = 64) -> Any:
    """A mapping of short names to non-negative counts (e.g. decode errors per key)."""
    def check(value: Any) -> dict:
        if not isinstance(value, dict) or len(value) > max_len:
            raise ValueError(f"expected a mapping of at most {max_len} name: count pairs, got {value!r:.40}")
        for k, v in value.items():
            if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"expected name: count, got {k!r}: {v!r}")
        return dict(value)
    return check


@dataclass(frozen=True)
class PoseTelemetry(Message):
    """Where the robot is: its hallway, where along it, and what the network sees.

    ``along_m`` / ``x`` / ``y`` / ``heading`` place the robot on the map: metres from the start of
    ``along_hallway``, the map point there and the hallway's direction of travel (radians,
    counter-clockwise from +x). ``source`` says where they come from: ``fused`` (the edge's
    positioning, with ``sigma_m``), ``odometry`` (the service's own count since the robot turned
    into the hallway), ``none`` (all of them None)."""

    robot: str = checked(Robot())
    t: float = checked(Float(0.0))
    hallway: int | None = checked(Optional(Int(1, 63)))  # filtered localisation
    hallway_raw: int | None = checked(Optional(Int(0, 63)))  # last raw argmax
    hallway_conf: float = checked(Float(0.0, 1.0))
    intersection: float = checked(Float(0.0, 1.0))  # probability
    goal: tuple[float, float] | None = checked(Optional(Pair(Float(0.0, 1.0))))  # normalised image x, y
    seq: int = checked(Int())  # sequence number of the last prediction
    age_s: float | None = checked(Optional(Float(0.0)))  # seconds since that prediction was handled
    along_hallway: int | None = checked(Optional(Int(1, 63)), default=None)
    along_m: float | None = checked(Optional(Float(0.0)), default=None)
    sigma_m: float | None = checked(Optional(Float(0.0)), default=None)
    x: float | None = checked(Optional(Float()), default=None)
    y: float | None = checked(Optional(Float()), default=None)
    heading: float | None = checked(Optional(Float(-math.pi - 1e-6, math.pi + 1e-6)), default=None)
    source: str = checked(Str(16, POSE_SOURCES), default="none")
    # the last prediction's driveable boundary: 64 columns, fraction of image height x 255 (paper A Fig. 3)
    driveable: tuple[int, ...] | None = checked(Optional(ListOf(Int(0, 255), 64)), default=None)


@dataclass(frozen=True)
class MissionTelemetry(Message):
    """The robot's current (or last) mission."""

    robot: str = checked(Robot())
    t: float = checked(Float(0.0))
    id: str | None = checked(Optional(Str(64)))
    state: str = checked(Str(16, MISSION_STATES))
    dest: str | None = checked(Optional(Str(64)))  # as the operator gave it
    dest_hallway: int | None = checked(Optional(Int(1, 63)))
    steps: tuple[RouteStep, ...] = checked(ListOf(Nested(RouteStep), 64))
    step: int | None = checked(Optional(Int(0, 1024)))  # index into steps
    replans: int = checked(Int())
    reason: str = checked(Str(TEXT_MAX))  # why it is paused / failed / canceled, or re-planned around a block


@dataclass(frozen=True)
class EventSummary(Message):
    """One recent edge event, as safety telemetry lists it."""

    HAS_ROBOT: ClassVar[bool] = False
    t: float = checked(Float(0.0))  # Unix seconds of the edge's t_ns
    kind: str = checked(Str(32))
    detail: str = checked(Str(TEXT_MAX))
    hallway: int | None = checked(Optional(Int(0, 63)))


@dataclass(frozen=True)
class SafetyTelemetry(Message):
    """The edge's safety state as its status reports it, and the last events."""

    robot: str = checked(Robot())
    t: float = checked(Float(0.0))
    state: str = checked(Str(16, (*SAFETY_STATES, UNKNOWN)))
    reason: str = checked(Str(TEXT_MAX))
    mode: str = checked(Str(16, (*MODES, UNKNOWN)))
    last_events: tuple[EventSummary, ...] = checked(ListOf(Nested(EventSummary), 10))


@dataclass(frozen=True)
class HealthTelemetry(Message):
    """How well the robot and its link work, and what the service counted."""

    robot: str = checked(Robot())
    t: float = checked(Float(0.0))
    frame_hz: float = checked(Float(0.0))  # from the edge's status
    infer_ms: float = checked(Float(0.0))
    e2e_ms: float = checked(Float(0.0))
    edge_drops: int = checked(Int())  # frames the edge reports dropping
    predictions: int = checked(Int())  # predictions the service handled
    seq_gaps: int = checked(Int())  # predictions missing by sequence number
    events: int = checked(Int())  # events persisted and handled
    decode_errors: int = checked(Int())  # all bad payloads for this robot
    decode_errors_by_key: dict = checked(Counts())  # per key kind: prediction, status, event, request
    latency_p50_ms: float | None = checked(Optional(Float(0.0)))  # t_capture_ns -> handled in the service
    latency_p99_ms: float | None = checked(Optional(Float(0.0)))
    link: str = checked(Str(8, LINK_STATES))  # up: an edge status arrived within the link timeout
    link_changes: int = checked(Int())  # up/down transitions seen
    edge_alive: bool = checked(Bool())  # the edge's liveliness token is present
    map_match: bool | None = checked(Optional(Bool()))  # the edge's map hash equals the service's


@dataclass(frozen=True)
class FleetEntry(Message):
    """One robot in the fleet line."""

    HAS_ROBOT: ClassVar[bool] = False
    robot: str = checked(Robot())
    alive: bool = checked(Bool())
    link: str = checked(Str(8, LINK_STATES))
    mode: str = checked(Str(16, (*MODES, UNKNOWN)))
    safety: str = checked(Str(16, (*SAFETY_STATES, UNKNOWN)))
    hallway: int | None = checked(Optional(Int(1, 63)))
    mission: str | None = checked(Optional(Str(64)))
    state: str = checked(Str(16, MISSION_STATES))
    dest: str | None = checked(Optional(Str(64)))
    step: int | None = checked(Optional(Int(0, 1024)))


@dataclass(frozen=True)
class BlockedHallway(Message):
    """A hallway an edge found no path through: planning avoids both directions until the mark expires."""

    HAS_ROBOT: ClassVar[bool] = False
    hallway: int = checked(Int(1, 63))  # the directed ID the robot was driving
    reverse: int = checked(Int(1, 63))  # its other direction, avoided as well
    robot: str = checked(Robot())  # who reported it (the latest report, if several did)
    detail: str = checked(Str(TEXT_MAX))  # the edge's reason
    left_s: float = checked(Float(0.0))  # seconds until the mark expires


@dataclass(frozen=True)
class FleetTelemetry(Message):
    """Every robot the service knows, one entry each (``hallnav/fleet/telemetry``)."""

    HAS_ROBOT: ClassVar[bool] = False
    t: float = checked(Float(0.0))
    map: str = checked(Str(16))  # hash of the map the service plans on
    robots: tuple[FleetEntry, ...] = checked(ListOf(Nested(FleetEntry), 4096))
    decode_errors: int = checked(Int(), default=0)  # bad payloads on keys of robots it does not know or forgot
    robots_refused: int = checked(Int(), default=0)  # inputs from robots beyond max_robots, ignored
    closed: tuple[int, ...] = checked(ListOf(Int(1, 63), 64), default=())  # directed IDs an operator closed
    blocked: tuple[BlockedHallway, ...] = checked(ListOf(Nested(BlockedHallway), 64), default=())
    v: int = checked(Int(SCHEMA_VERSION, SCHEMA_VERSION), default=SCHEMA_VERSION)


TELEMETRY_CLASSES: dict[str, type[Message]] = {
    "pose": PoseTelemetry,
    "mission": MissionTelemetry,
    "safety": SafetyTelemetry,
    "health": HealthTelemetry,
}


def percentile(values: list[float], q: float, ordered: bool = False) -> float | None:
    """The ``q`` quantile (0..1) of ``values`` (``ordered``: sorted already) by nearest rank; None for none."""
    if not values:
        return None
    if not ordered:
        values = sorted(values)
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


class Window:
    """The last ``size`` values, kept in order of arrival and in sorted order, for quantiles.

    Health telemetry asks every robot's latency quantiles twice a second; sorting 2000 values each time
    (200 us) was 8 % of a core for 200 robots. Keeping them sorted costs about 1 us per value added."""

    def __init__(self, size: int):
        self._arrived: collections.deque[float] = collections.deque(maxlen=size)
        self._sorted: list[float] = []

    def append(self, value: float) -> None:
        if len(self._arrived) == self._arrived.maxlen:
            del self._sorted[bisect.bisect_left(self._sorted, self._arrived[0])]   # the oldest leaves
        self._arrived.append(value)
        bisect.insort(self._sorted, value)

    def quantile(self, q: float) -> float | None:
        return percentile(self._sorted, q, ordered=True)

    def __len__(self) -> int:
        return len(self._arrived)

    def __iter__(self) -> Iterator[float]:
        return iter(self._arrived)


def _on_map(map_: Map, hallway: int, along: float, source: str, sigma: float | None) -> dict[str, Any]:
    d = map_.directed[hallway]
    s = min(max(along, 0.0), d.length)
    x, y = d.point_at(s)
    return {"along_hallway": hallway, "along_m": s, "x": float(x), "y": float(y), "heading": d.heading_at(s),
            "source": source, "sigma_m": sigma}


def robot_telemetry(r: RobotState, kind: str, map_hash: str, wall: float, mono: float,
                    map_: Map | None = None, fraction: float | None = None) -> Message:
    """The value of ``hallnav/<r>/telemetry/<kind>`` at Unix time ``wall`` (``mono``: the monotonic
    clock the robot state's times are on, for ages); ``map_hash``: the map the service plans on;
    ``fraction``: how far along ``r.hallway`` of ``map_`` the robot is (None: not known)."""
    st, p, m = r.status, r.last_pred, r.mission
    if kind == "pose":
        where: dict[str, Any] = {}
        if map_ is not None and st is not None and st.along_hallway in map_.directed and st.along_m is not None:
            where = _on_map(map_, st.along_hallway, st.along_m, "fused", st.along_sigma_m)
        elif map_ is not None and fraction is not None and r.hallway in map_.directed:
            where = _on_map(map_, r.hallway, fraction * map_.directed[r.hallway].length, "odometry", None)
        return PoseTelemetry(robot=r.name, t=wall, hallway=r.hallway, hallway_raw=p.hallway if p else None,
                             hallway_conf=p.hallway_conf if p else 0.0, intersection=p.intersection if p else 0.0,
                             goal=p.goal if p else None, seq=p.seq if p else 0,
                             age_s=max(0.0, mono - r.pred_mono) if r.pred_mono is not None else None,
                             driveable=tuple(p.driveable) if p else None, **where)
    if kind == "mission":
        return MissionTelemetry(robot=r.name, t=wall, id=m.id if m else None, state=m.state if m else "idle",
                                dest=m.dest if m else None, dest_hallway=m.dest_hallway if m else None,
                                steps=m.steps if m else (), step=m.step if m else None,
                                replans=m.replans if m else 0, reason=m.reason if m else "")
    if kind == "safety":
        return SafetyTelemetry(robot=r.name, t=wall, state=st.safety if st else UNKNOWN,
                               reason=st.safety_reason if st else "", mode=st.mode if st else UNKNOWN,
                               last_events=tuple(r.last_events))
    if kind != "health":
        raise ValueError(f"telemetry kind must be one of {', '.join(TELEMETRY_CLASSES)}, got {kind!r}")
    by_key = dict(r.decode_errors)
    if st is not None and st.bad_commands:
        by_key["cmd"] = st.bad_commands       # counted on the edge, which refused them
    return HealthTelemetry(
        robot=r.name, t=wall, frame_hz=st.frame_hz if st else 0.0, infer_ms=st.infer_ms if st else 0.0,
        e2e_ms=st.e2e_ms if st else 0.0, edge_drops=st.drops if st else 0, predictions=r.predictions,
        seq_gaps=r.seq_gaps, events=r.events, decode_errors=sum(by_key.values()),
        decode_errors_by_key=by_key, latency_p50_ms=r.latencies.quantile(0.50),
        latency_p99_ms=r.latencies.quantile(0.99), link="up" if r.link_up else "down",
        link_changes=r.link_changes, edge_alive=r.alive, map_match=(st.map == map_hash) if st else None)


def fleet_telemetry(robots: Iterable[RobotState], map_hash: str, decode_errors: int, wall: float,
                    robots_refused: int = 0, closed: Iterable[int] = (),
                    blocked: Iterable[BlockedHallway] = ()) -> FleetTelemetry:
    """The fleet line at Unix time ``wall``; ``decode_errors``: bad payloads of no known robot;
    ``closed``: the directed IDs of closed hallways; ``blocked``: the hallways marked blocked now."""
    entries = []
    for r in robots:
        st, m = r.status, r.mission
        entries.append(FleetEntry(robot=r.name, alive=r.alive, link="up" if r.link_up else "down",
                                  mode=st.mode if st else UNKNOWN, safety=st.safety if st else UNKNOWN,
                                  hallway=r.hallway, mission=m.id if m else None,
                                  state=m.state if m else "idle", dest=m.dest if m else None,
                                  step=m.step if m else None))
    return FleetTelemetry(t=wall, map=map_hash, robots=tuple(entries), decode_errors=decode_errors,
                          robots_refused=robots_refused, closed=tuple(sorted(closed)), blocked=tuple(blocked))
