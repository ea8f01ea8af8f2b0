"""What the mission core keeps per robot and per mission (pure data; ``mission.Missions`` changes it)."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from hallnav.offboard.effects import OnAck
from hallnav.offboard.store import MissionRow
from hallnav.offboard.telemetry import Window
from hallnav.shared.messages import Command, EdgeStatus, Prediction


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
    edge_declined: bool = False  # the edge would not go on with it (resume refused): re-plan instead
    blocked_pending: tuple[int, str] | None = None  # (hallway, detail) of a blocked event that came mid-dispatch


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
    latencies: Window = field(default_factory=lambda: Window(2000))   # ms, capture -> handled
    last_events: collections.deque = field(default_factory=lambda: collections.deque(maxlen=10))
    mission: Mission | None = None
    entered: tuple[int, float] | None = None  # (hallway, odometry at its start): see blocked.position
    dirty: set = field(default_factory=set)
    next_publish: float = 0.0
    heard_mono: float = 0.0  # when the robot last sent anything (for forgetting robots that went away)

    @property
    def odometry(self) -> float | None:
        """Metres driven, from the latest edge status (None before the first)."""
        return self.status.odometry_m if self.status is not None else None


@dataclass
class Pending:
    token: str
    robot: str
    command: Command
    on_ack: OnAck
    started: float
    done_at: float | None = None
