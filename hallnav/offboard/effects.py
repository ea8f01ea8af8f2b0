"""What the mission core asks its caller to do, as values; and the clock it is given.

The core (``mission.Missions``, ``requests``) never calls Zenoh: every entry point
takes a ``Now`` and returns a list of these effects, which the adapter
(``service.MissionService``) carries out in order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hallnav.offboard.telemetry import FleetTelemetry
from hallnav.shared.messages import Ack, Command, Message, MissionReply, MissionRequest


@dataclass(frozen=True)
class Now:
    """The clock as the caller read it: ``mono`` (monotonic s) for the rules, ``wall`` (Unix s) for stamps."""

    mono: float
    wall: float

    def after(self, seconds: float) -> Now:
        return Now(self.mono + seconds, self.wall + seconds)


@dataclass
class Request:
    """An operator's request while it waits for its reply (maybe on an edge Ack)."""

    handle: Any  # the caller's (a Zenoh query); never looked at here
    as_json: bool  # reply in JSON, as the request came
    request: MissionRequest | None  # None: it did not decode


@dataclass(frozen=True)
class Send:
    """Send ``command`` to the edge of ``command.robot``; its Ack goes to ``on_ack(command.id, ...)``."""

    command: Command


@dataclass(frozen=True)
class Reply:
    """Answer the request ``to`` with ``reply`` (then the request is done)."""

    to: Request
    reply: MissionReply


@dataclass(frozen=True)
class Publish:
    """Put ``value`` on ``hallnav/<robot>/telemetry/<kind>``."""

    robot: str
    kind: str
    value: Message


@dataclass(frozen=True)
class PublishFleet:
    """Put ``value`` on ``hallnav/fleet/telemetry``."""

    value: FleetTelemetry


Effect = Send | Reply | Publish | PublishFleet
OnAck = Callable[[Ack | None, str, Now], None]
