"""Operator actions from the page: checked here, before anything reaches the network (pure).

A page sends ``POST /api/action`` with a JSON object::

    {"action": "goto", "robot": "r1", "dest": "library"}     # or a directed hallway ID, "3"
    {"action": "pause" | "resume" | "cancel" | "stop" | "estop" | "reset", "robot": "r1"}
    {"action": "close_hallway" | "open_hallway", "hallway": 25}

``parse_action`` turns it into an ``Action`` or raises ``ActionError`` with the
HTTP status and a one-line reason (bad JSON, an unknown action, field or robot,
a destination or hallway the map does not have). ``mission_request`` and
``edge_command`` build the messages exactly as the operator CLI does
(hallnav/offboard/operator.py): a ``MissionRequest`` to the mission service,
and, for an e-stop (and a reset while the service is down), a ``Command`` to the
edge's cmd queryable.
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass
from typing import Any

from hallnav.shared import keys
from hallnav.shared.messages import Ack, Command, MissionReply, MissionRequest

ROBOT_ACTIONS = ("goto", "pause", "resume", "cancel", "stop", "estop", "reset")
HALLWAY_ACTIONS = ("close_hallway", "open_hallway")
ACTIONS = ROBOT_ACTIONS + HALLWAY_ACTIONS
MAX_BODY = 4096                  # bytes of an action or login request
FLEET_ROBOT = "all"              # requests about the whole fleet go to hallnav/all/mission/request (operator.py)
_FIELDS = {"action", "robot", "dest", "hallway"}


class ActionError(Exception):
    """A request the server refuses: ``status`` is the HTTP status, the message the reason."""

    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass(frozen=True)
class Action:
    action: str
    robot: str                    # FLEET_ROBOT for hallway actions
    dest: str | None = None
    hallway: int | None = None


def map_ids(map_value: dict | None) -> tuple[set[int], set[str]]:
    """(directed hallway IDs, place names) of the map JSON ``hallnav/map`` serves."""
    if not map_value:
        return set(), set()
    ids = {int(i) for h in map_value.get("hallways", []) for i in h.get("ids", [])}
    places = {str(p.get("name")) for p in map_value.get("places", [])}
    return ids, places


def parse_json_body(body: bytes) -> dict:
    """A request body as a JSON object, or ActionError (413 too large, 400 not a JSON object)."""
    if len(body) > MAX_BODY:
        raise ActionError(413, f"request body of {len(body)} bytes is over the {MAX_BODY}-byte limit")
    try:
        value = json.loads(body)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ActionError(400, f"request body is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ActionError(400, f"request body must be a JSON object, got {type(value).__name__}")
    return value


def parse_action(value: dict, robots: set[str], map_value: dict | None) -> Action:
    """Check an action request against the robots the dashboard knows and the map it has."""
    unknown = set(value) - _FIELDS
    if unknown:
        raise ActionError(400, f"unknown field(s) {', '.join(sorted(unknown))}: expected {', '.join(sorted(_FIELDS))}")
    action = value.get("action")
    if action not in ACTIONS:
        raise ActionError(400, f"unknown action {action!r:.40}: expected one of {', '.join(ACTIONS)}")
    ids, places = map_ids(map_value)
    if action in HALLWAY_ACTIONS:
        hallway = value.get("hallway")
        if isinstance(hallway, bool) or not isinstance(hallway, int) or not 1 <= hallway <= 63:
            raise ActionError(400, f"{action}: hallway must be a directed hallway ID 1..63, got {hallway!r:.40}")
        if ids and hallway not in ids:
            raise ActionError(400, f"{action}: hallway {hallway} is not in the map (IDs {min(ids)}..{max(ids)})")
        return Action(action, FLEET_ROBOT, hallway=hallway)
    raw: Any = value.get("robot")   # unchecked JSON: check_robot refuses a non-string as well
    try:
        robot = keys.check_robot(raw)
    except ValueError as exc:
        raise ActionError(400, f"{action}: {exc}"[:300]) from None
    if robot not in robots:
        raise ActionError(404, f"unknown robot {robot!r}: the dashboard has no telemetry from it")
    if action != "goto":
        if value.get("dest") is not None or value.get("hallway") is not None:
            raise ActionError(400, f"{action} takes no dest or hallway")
        return Action(action, robot)
    dest = value.get("dest")
    if isinstance(dest, int) and not isinstance(dest, bool):
        dest = str(dest)
    if not isinstance(dest, str) or not dest or len(dest) > 64:
        raise ActionError(400, f"goto: dest must be a place name or a directed hallway ID, got {dest!r:.40}")
    if map_value:
        if dest.isdigit():
            if int(dest) not in ids:
                raise ActionError(400, f"goto: hallway {dest} is not in the map")
        elif dest not in places:
            raise ActionError(400, f"goto: unknown destination {dest!r}: places are {', '.join(sorted(places))}")
    return Action(action, robot, dest=dest)


def mission_request(action: Action, sender: str) -> MissionRequest:
    return MissionRequest(robot=action.robot, op=action.action, dest=action.dest, hallway=action.hallway,
                          id="", sender=sender[:64])


def edge_command(robot: str, kind: str, sender: str) -> Command:
    return Command(robot=robot, kind=kind, id=uuid.uuid4().hex[:16], t_ns=time.time_ns(), sender=sender[:64])


def reply_json(reply: MissionReply) -> dict[str, Any]:
    """What the page shows of the mission service's answer."""
    return {"ok": reply.ok, "code": reply.code, "reason": reply.reason, "mission": reply.mission,
            "state": reply.state, "steps": [{"hallway": s.hallway, "turn": s.turn, "stop_at": s.stop_at}
                                            for s in reply.steps], "detail": reply.detail}


def ack_json(ack: Ack) -> dict[str, Any]:
    return {"ok": ack.accepted, "code": "ok" if ack.accepted else "refused", "reason": ack.reason,
            "mode": ack.mode}
