"""The messages of the robot link and the mission service, with strict codecs.

Robot-link messages travel as msgpack (``pack`` / ``unpack``); the same
classes have a JSON form (``to_json`` / ``from_json``) for telemetry, logs and
operators typing requests by hand. Every message carries ``v`` (schema
version) and ``robot``. Decoding checks every field and raises ``DecodeError``
whose ``field`` names the culprit, e.g.::

    Prediction.hallway_conf: expected a number in 0..1, got 1.7

Constructing a message in code runs the same checks, so a bug on the sending
side is caught before anything leaves the process. This module is pure: no
network, no numpy.
"""

from __future__ import annotations

import dataclasses
import json
import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import repeat
from typing import TYPE_CHECKING, Any, ClassVar

import msgpack

from hallnav.shared.checks import (  # noqa: F401 -- re-exported: the messages' own checks
    INT64_MAX,
    Bool,
    Bytes,
    Check,
    Float,
    Int,
    ListOf,
    Optional,
    Pair,
    Robot,
    Str,
)
from hallnav.shared.checks import got as _got
from hallnav.shared.contract import NUM_COLUMNS

if TYPE_CHECKING:
    from typing_extensions import Self  # typing.Self is 3.11+; this module still runs on 3.10

SCHEMA_VERSION = 1
MAX_PAYLOAD = 64 * 1024  # no hallnav message is near this; bigger is hostile or broken
TEXT_MAX = 300   # every free-text field (details, reasons): what a message accepts, every consumer can hold
MAX_DEPTH = 6    # the deepest hallnav message is a Command: map -> steps list -> step map


class DecodeError(ValueError):
    """A payload is not a valid message; ``field`` names what is wrong."""

    def __init__(self, message_type: str, field_name: str, problem: str):
        self.message_type = message_type
        self.field = field_name
        self.problem = problem
        super().__init__(f"{message_type}.{field_name}: {problem}" if field_name else f"{message_type}: {problem}")


# --- helpers (the field checks are in hallnav.shared.checks) -----------------


def clip(text: str, limit: int = TEXT_MAX) -> str:
    """``text`` cut to ``limit`` characters (with an ellipsis): for reasons built from other text."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _depth(value: Any) -> int:
    """How deeply lists and maps nest in ``value`` (iterative: a hostile payload cannot overflow it).

    Only containers go on the stack: a Prediction's 13 scalars cost one ``isinstance`` each."""
    if not isinstance(value, _CONTAINERS):
        return 0
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if depth > MAX_DEPTH:
            return depth
        children = [*item, *item.values()] if isinstance(item, dict) else item   # keys too: a tuple key nests
        if any(map(isinstance, children, repeat(_CONTAINERS))):   # in C: most items hold scalars only
            stack.extend((child, depth + 1) for child in children if isinstance(child, _CONTAINERS))
    return deepest


_CONTAINERS = (list, tuple, dict)
_call = getattr(operator, "call", lambda check, value: check(value))   # operator.call is 3.11+


def Nested(cls: type[Message]) -> Check:
    def check(value: Any) -> Message:
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"expected a {cls.__name__} mapping, got {_got(value)}")
        try:
            return cls.from_dict(value, nested=True)
        except DecodeError as exc:
            raise ValueError(f"{exc.field}: {exc.problem}") from None
    return check


def _check_version(message_type: str, version: Any) -> None:
    if type(version) is not int or version != SCHEMA_VERSION:   # exact: true and 1.0 are not 1
        raise DecodeError(message_type, "v", f"unsupported schema version {_got(version)} "
                                             f"(this build speaks v{SCHEMA_VERSION})")


def _json_default(value: Any) -> Any:
    if isinstance(value, bytes):
        return list(value)
    raise TypeError(f"cannot encode {type(value).__name__}")


# One encoder for every to_json: json.dumps with any option builds a new JSONEncoder per call.
_JSON = json.JSONEncoder(default=_json_default, separators=(",", ":"))


def _default_of(f: dataclasses.Field) -> Callable[[], Any] | None:
    """What makes the value of field ``f`` when a payload leaves it out (None: it must be there)."""
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory
    if f.default is not dataclasses.MISSING:
        value = f.default
        return lambda: value
    return None


def checked(check: Check, **kwargs: Any) -> Any:
    """A dataclass field with its check."""
    return field(metadata={"check": check}, **kwargs)


# --- the message base -------------------------------------------------------


class Message:
    """Base of every message: validation, msgpack and JSON codecs.

    Subclasses are frozen dataclasses whose fields carry a ``check``.
    ``PACK_AS_ARRAY`` packs the fields positionally (no names on the wire),
    which keeps the per-frame ``Prediction`` small.
    """

    PACK_AS_ARRAY: ClassVar[bool] = False
    HAS_ROBOT: ClassVar[bool] = True
    _FIELDS: ClassVar[tuple[tuple[str, Check, Callable[[], Any] | None], ...] | None] = None   # see _fields
    _COLUMNS: ClassVar[tuple[tuple[str, ...], tuple[Check, ...]] | None] = None   # see _columns
    if TYPE_CHECKING:
        # What @dataclass gives every subclass; it lets the type checker take a Message for a dataclass.
        __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        fields, name = self._fields(), ""
        values = self.__dict__   # frozen: write past __setattr__, as dataclasses do
        try:
            for name, check, _ in fields:
                values[name] = check(values[name])
        except (ValueError, TypeError, OverflowError) as exc:   # a decoder is total: one typed error
            raise DecodeError(type(self).__name__, name, str(exc)) from None

    @classmethod
    def _fields(cls) -> tuple[tuple[str, Check, Callable[[], Any] | None], ...]:
        """(name, check, default) of each field, in order; the default makes the value of a field that
        is absent, None for a required one.

        Computed once per class: ``dataclasses.fields`` per message was a tenth of the decode time."""
        cached = cls.__dict__.get("_FIELDS")
        if cached is None:
            cached = tuple((f.name, f.metadata["check"], _default_of(f)) for f in dataclasses.fields(cls))
            if cls.HAS_ROBOT and any(name == "v" for name, _, _ in cached):
                raise TypeError(f"{cls.__name__}: a field named v would shadow the schema version")
            cls._FIELDS = cached
        return cached

    @classmethod
    def _columns(cls) -> tuple[tuple[str, ...], tuple[Check, ...]]:
        """The fields' names and checks, each in field order (once per class, as ``_fields``)."""
        cached = cls.__dict__.get("_COLUMNS")
        if cached is None:
            fields = cls._fields()
            cached = cls._COLUMNS = (tuple(name for name, _, _ in fields), tuple(check for _, check, _ in fields))
        return cached

    # dict form -----------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"v": SCHEMA_VERSION} if self.HAS_ROBOT else {}
        values = self.__dict__
        for name, _, _ in self._fields():
            value = values[name]
            if isinstance(value, _NESTS):   # rare: test once for both
                value = value.to_dict() if isinstance(value, Message) else \
                    [item.to_dict() if isinstance(item, Message) else item for item in value]
            out[name] = value
        return out

    @classmethod
    def from_dict(cls, data: Any, nested: bool = False) -> Self:
        if not isinstance(data, dict):
            raise DecodeError(cls.__name__, "", f"expected a mapping, got {_got(data)}")
        if not nested and _depth(data) > MAX_DEPTH:
            raise DecodeError(cls.__name__, "", f"nested deeper than {MAX_DEPTH} levels")
        return cls._from_mapping(data, nested)

    @classmethod
    def _from_mapping(cls, data: dict, nested: bool) -> Self:
        """``from_dict`` after the depth check (``unpack`` has made it already: once per payload is enough)."""
        name = cls.__name__
        versioned = cls.HAS_ROBOT and not nested
        if versioned:
            if "v" not in data:
                raise DecodeError(name, "v", "missing")
            _check_version(name, data["v"])
        values: list[Any] = []
        present = int(versioned)
        for field_name, _, default in cls._fields():
            if field_name in data:
                values.append(data[field_name])
                present += 1
            elif default is None:
                raise DecodeError(name, field_name, "missing")
            else:
                values.append(default())
        if len(data) != present:   # a key that is no field
            known = {field_name for field_name, _, _ in cls._fields()} | ({"v"} if versioned else set())
            raise DecodeError(name, sorted(str(k) for k in data if k not in known)[0], "unknown field")
        return cls._checked(values)

    @classmethod
    def _checked(cls, values: list[Any]) -> Self:
        """A message of the field ``values`` in order, each through its check (what ``__init__`` does,
        without setting every field twice: decoding makes one of these per message)."""
        if cls.__post_init__ is not Message.__post_init__:   # a class with checks of its own: the long way
            return cls(**{field_name: value for (field_name, _, _), value in zip(cls._fields(), values)})
        names, checks = cls._columns()
        message = object.__new__(cls)
        try:
            message.__dict__.update(zip(names, map(_call, checks, values)))
        except (ValueError, TypeError, OverflowError):   # again one by one, for the error that names the field
            message.__dict__.update(zip(names, values))
            message.__post_init__()
        return message

    # msgpack ---------------------------------------------------------------
    def pack(self) -> bytes:
        if self.PACK_AS_ARRAY:
            values = self.__dict__
            return msgpack.packb([SCHEMA_VERSION, *[values[name] for name, _, _ in self._fields()]],
                                 use_bin_type=True, use_single_float=True)
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    @classmethod
    def unpack(cls, payload: bytes | bytearray | memoryview) -> Self:
        name = cls.__name__
        payload = bytes(payload)
        if len(payload) > MAX_PAYLOAD:
            raise DecodeError(name, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
        try:
            data = msgpack.unpackb(payload, raw=False, strict_map_key=True,
                                   max_bin_len=MAX_PAYLOAD, max_str_len=MAX_PAYLOAD,
                                   max_array_len=4096, max_map_len=256)
        except Exception as exc:  # msgpack raises many types for garbage (and a stack error for deep nesting)
            raise DecodeError(name, "", f"not msgpack ({type(exc).__name__})") from None
        if _depth(data) > MAX_DEPTH:
            raise DecodeError(name, "", f"nested deeper than {MAX_DEPTH} levels")
        if not cls.PACK_AS_ARRAY:
            if not isinstance(data, dict):
                raise DecodeError(name, "", f"expected a mapping, got {_got(data)}")
            return cls._from_mapping(data, nested=False)
        fields = cls._fields()
        if not isinstance(data, list) or len(data) != len(fields) + 1:
            raise DecodeError(name, "", f"expected an array of {len(fields) + 1} values, got {_got(data)}")
        _check_version(name, data[0])   # positional: every field is there, and nothing else
        return cls._checked(data[1:])

    # JSON --------------------------------------------------------------------
    def to_json(self) -> str:
        return _JSON.encode(self.to_dict())

    @classmethod
    def from_json(cls, payload: str | bytes) -> Self:
        name = cls.__name__
        if len(payload) > MAX_PAYLOAD:
            raise DecodeError(name, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
        try:
            data = json.loads(payload)
        except RecursionError:
            raise DecodeError(name, "", f"nested deeper than {MAX_DEPTH} levels") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise DecodeError(name, "", f"not JSON ({exc.__class__.__name__})") from None
        return cls.from_dict(data)

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview) -> Self:
        """msgpack, or JSON when the payload is a JSON object (hand-typed requests; leading blanks allowed)."""
        payload = bytes(payload)
        if payload.lstrip(b" \t\r\n")[:1] == b"{":
            return cls.from_json(payload)
        return cls.unpack(payload)

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)


_NESTS = (Message, tuple)   # field values that to_dict turns into dicts or lists


# --- the messages ------------------------------------------------------------

MODES = ("idle", "following", "turning", "stopped", "estop", "teleop")
SAFETY_STATES = ("ok", "slow", "stop", "estop")
EVENT_KINDS = ("safety_stop", "safety_clear", "estop", "intersection", "turn_start", "turn_done",
               "arrived", "off_route", "fault", "link_lost", "link_restored",
               "mission_started", "paused", "resumed", "canceled", "collision", "blocked", "recovery")
STEP_TURNS = ("straight", "left", "right", "back", "none")
COMMAND_KINDS = ("route", "pause", "resume", "cancel", "stop", "estop", "reset", "teleop", "mute", "unmute")
GUIDE_SIDES = ("ahead", "left", "right")
# Spoken guidance, most urgent first: an announcement's priority is its index here.
ANNOUNCE_KINDS = ("stop", "obstacle", "turn", "distance", "progress")
MISSION_OPS = ("goto", "cancel", "pause", "resume", "stop", "estop", "reset",
               "close_hallway", "open_hallway", "status")
REPLY_CODES = ("ok", "bad_request", "unknown_destination", "no_route", "robot_offline",
               "refused", "timeout", "unknown_robot")
HASH = Str(16)


@dataclass(frozen=True)
class Prediction(Message):
    """Per-frame network output (edge → any), ≤ 160 bytes packed."""

    PACK_AS_ARRAY: ClassVar[bool] = True
    robot: str = checked(Robot())
    seq: int = checked(Int())
    t_capture_ns: int = checked(Int())
    hallway: int = checked(Int(0, 63))  # raw argmax directed ID
    hallway_conf: float = checked(Float(0.0, 1.0))
    hallway_filtered: int | None = checked(Optional(Int(1, 63)))  # mode of the last confident outputs
    driveable: bytes = checked(Bytes(NUM_COLUMNS))  # per column: driveable fraction of height x 255
    intersection: float = checked(Float(0.0, 1.0))
    goal: tuple[float, float] = checked(Pair(Float(0.0, 1.0)))  # normalised image x, y
    infer_ms: float = checked(Float(0.0, 1e6))
    model: str = checked(HASH)
    map: str = checked(HASH)

    @staticmethod
    def encode_driveable(fractions: Any) -> bytes:
        """64 fractions of image height (0..1) as 64 bytes."""
        return bytes(min(255, max(0, int(round(float(f) * 255.0)))) for f in fractions)

    def driveable_fractions(self) -> list[float]:
        return [b / 255.0 for b in self.driveable]


@dataclass(frozen=True)
class EdgeStatus(Message):
    """The edge's state (edge → any), 5 Hz and on change."""

    robot: str = checked(Robot())
    t_ns: int = checked(Int())
    mode: str = checked(Str(16, MODES))
    safety: str = checked(Str(16, SAFETY_STATES))
    safety_reason: str = checked(Str(TEXT_MAX))
    v_cmd: float = checked(Float(-10.0, 10.0))
    w_cmd: float = checked(Float(-20.0, 20.0))
    mission: str | None = checked(Optional(Str(64)))
    route_step: int | None = checked(Optional(Int(0, 1024)))
    hallway: int | None = checked(Optional(Int(1, 63)))  # filtered localisation
    frame_hz: float = checked(Float(0.0, 1e4))
    infer_ms: float = checked(Float(0.0, 1e6))
    e2e_ms: float = checked(Float(0.0, 1e6))
    drops: int = checked(Int())
    map: str = checked(HASH)
    model: str = checked(HASH)
    odometry_m: float = checked(Float(0.0, 1e9), default=0.0)
    bad_commands: int = checked(Int(), default=0)  # edge/cmd payloads that did not decode, since start
    # where along which hallway the edge's positioning puts the robot while a route runs (None: not known)
    along_hallway: int | None = checked(Optional(Int(1, 63)), default=None)
    along_m: float | None = checked(Optional(Float(0.0, 1e4)), default=None)
    along_sigma_m: float | None = checked(Optional(Float(0.0, 1e4)), default=None)


@dataclass(frozen=True)
class Event(Message):
    """Something happened on the edge (edge → any), reliable."""

    robot: str = checked(Robot())
    t_ns: int = checked(Int())
    kind: str = checked(Str(32, EVENT_KINDS))
    detail: str = checked(Str(TEXT_MAX), default="")
    mission: str | None = checked(Optional(Str(64)), default=None)
    hallway: int | None = checked(Optional(Int(0, 63)), default=None)
    seq: int = checked(Int(), default=0)   # 1, 2, ... within one run of the edge (0: not numbered)
    boot: int = checked(Int(), default=0)  # which run: the edge's start time in ns (with seq, the event's name)


@dataclass(frozen=True)
class EventsRequest(Message):
    """Ask an edge for its recent events after ``seq`` of run ``boot`` (all it has, if it runs another)."""

    robot: str = checked(Robot())
    boot: int = checked(Int(), default=0)
    after: int = checked(Int(), default=0)


@dataclass(frozen=True)
class RouteStep(Message):
    """Drive along ``hallway``; at its end take ``turn``; the last step stops at ``stop_at``."""

    HAS_ROBOT: ClassVar[bool] = False
    hallway: int = checked(Int(1, 63))
    turn: str = checked(Str(16, STEP_TURNS))
    stop_at: float | None = checked(Optional(Float(0.0, 1.0)), default=None)  # None: at the hallway's end


@dataclass(frozen=True)
class Command(Message):
    """An order for the edge (query on ``edge/cmd``); answered with an ``Ack``."""

    robot: str = checked(Robot())
    kind: str = checked(Str(16, COMMAND_KINDS))
    id: str = checked(Str(64), default="")
    mission: str | None = checked(Optional(Str(64)), default=None)
    steps: tuple[RouteStep, ...] = checked(ListOf(Nested(RouteStep), 64), default=())
    map: str | None = checked(Optional(HASH), default=None)  # map hash the route was planned on
    teleop_v: float = checked(Float(-10.0, 10.0), default=0.0)  # m/s
    teleop_w: float = checked(Float(-20.0, 20.0), default=0.0)  # rad/s
    deadman: bool = checked(Bool(), default=False)
    t_ns: int = checked(Int(), default=0)
    sender: str = checked(Str(64), default="")


@dataclass(frozen=True)
class Ack(Message):
    """The edge's answer to a ``Command``."""

    robot: str = checked(Robot())
    id: str = checked(Str(64))
    accepted: bool = checked(Bool())
    reason: str = checked(Str(TEXT_MAX), default="")
    mode: str = checked(Str(16, MODES), default="idle")


@dataclass(frozen=True)
class MissionRequest(Message):
    """An operator's request to the mission service (msgpack or JSON)."""

    robot: str = checked(Robot())
    op: str = checked(Str(16, MISSION_OPS))
    dest: str | None = checked(Optional(Str(64)), default=None)  # hallway ID or place name
    hallway: int | None = checked(Optional(Int(1, 63)), default=None)  # close/open
    id: str = checked(Str(64), default="")
    sender: str = checked(Str(64), default="")


@dataclass(frozen=True)
class MissionReply(Message):
    """The mission service's answer; ``code`` says why when not ``ok``."""

    robot: str = checked(Robot())
    ok: bool = checked(Bool())
    code: str = checked(Str(32, REPLY_CODES))
    reason: str = checked(Str(TEXT_MAX), default="")
    mission: str | None = checked(Optional(Str(64)), default=None)
    state: str | None = checked(Optional(Str(32)), default=None)
    steps: tuple[RouteStep, ...] = checked(ListOf(Nested(RouteStep), 64), default=())
    detail: str = checked(Str(4000), default="")  # e.g. JSON of a status summary


@dataclass(frozen=True)
class CmdVel(Message):
    """Velocity command for a real base (edge → ``drive/cmd_vel``); SI units."""

    robot: str = checked(Robot())
    t_ns: int = checked(Int())
    seq: int = checked(Int())
    linear: float = checked(Float(-10.0, 10.0))  # m/s, forward +
    angular: float = checked(Float(-20.0, 20.0))  # rad/s, CCW (left) +


@dataclass(frozen=True)
class GuideSteps(Message):
    """Whole steps of walkable floor ahead / left / right and the nearest named obstacle (edge →
    ``edge/guide``, every frame in guide mode; hallnav.edge.guide.steps)."""

    PACK_AS_ARRAY: ClassVar[bool] = True
    robot: str = checked(Robot())
    seq: int = checked(Int())
    t_capture_ns: int = checked(Int())
    step_m: float = checked(Float(0.05, 5.0))
    ahead: int = checked(Int(0, 255))
    left: int = checked(Int(0, 255))
    right: int = checked(Int(0, 255))
    obstacle_steps: int | None = checked(Optional(Int(0, 255)), default=None)
    obstacle_side: str | None = checked(Optional(Str(8, GUIDE_SIDES)), default=None)
    obstacle: str | None = checked(Optional(Str(32)), default=None)
    muted: bool = checked(Bool(), default=False)


@dataclass(frozen=True)
class Announcement(Message):
    """A spoken line (edge → ``guide/announce``, JSON); ``priority``: ``kind``'s index in ANNOUNCE_KINDS."""

    robot: str = checked(Robot())
    t_ns: int = checked(Int())
    seq: int = checked(Int())
    text: str = checked(Str(TEXT_MAX))
    kind: str = checked(Str(16, ANNOUNCE_KINDS))
    priority: int = checked(Int(0, len(ANNOUNCE_KINDS) - 1))
    steps: int | None = checked(Optional(Int(0, 255)), default=None)
    muted: bool = checked(Bool(), default=False)   # published while muted: the voice stayed silent

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.priority != (rank := ANNOUNCE_KINDS.index(self.kind)):
            raise DecodeError("Announcement", "priority", f"expected {rank} for {self.kind!r}, got {self.priority}")


ALL_MESSAGES: tuple[type[Message], ...] = (Prediction, EdgeStatus, Event, Command, Ack,
                                           MissionRequest, MissionReply, CmdVel, GuideSteps, Announcement)
