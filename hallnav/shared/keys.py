"""Every Zenoh key hallnav uses is built here; no key strings anywhere else.

Per robot ``r`` (a name such as ``r1``)::

    hallnav/<r>/edge/prediction      edge -> any      msgpack Prediction, best effort
    hallnav/<r>/edge/status          edge -> any      msgpack EdgeStatus, 5 Hz + on change
    hallnav/<r>/edge/event           edge -> any      msgpack Event, reliable
    hallnav/<r>/edge/cmd             queryable on edge: Command -> Ack
    hallnav/<r>/edge/alive           liveliness token of the edge
    hallnav/<r>/drive/cmd_vel        edge -> base     msgpack CmdVel (real base backend)
    hallnav/<r>/edge/guide           edge -> any      msgpack GuideSteps, every frame (guide mode)
    hallnav/<r>/guide/announce       edge -> phone, wearable, dashboard: JSON Announcement, on change
    hallnav/<r>/mission/request      queryable on offboard: MissionRequest -> MissionReply
    hallnav/<r>/telemetry/<kind>     offboard -> dashboards, JSON (pose, mission, safety, health)
    hallnav/fleet/telemetry          offboard -> dashboards, JSON, one line per robot
    hallnav/map                      queryable on offboard: the map in use, JSON
    hallnav/offboard/alive           liveliness token of the offboard
"""

from __future__ import annotations

import re

ROOT = "hallnav"
TELEMETRY_KINDS = ("pose", "mission", "safety", "health")
# Robot names become key chunks: no '/', '*', '$', '#', '?', spaces; not a reserved chunk.
_ROBOT_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,62}")   # fullmatch: "$" would let "r1\n" pass
_RESERVED = {"fleet", "map", "offboard"}


def check_robot(robot: str) -> str:
    """Return ``robot`` if it is a valid robot name, else raise ValueError naming it."""
    if not isinstance(robot, str) or not _ROBOT_RE.fullmatch(robot) or robot in _RESERVED:
        raise ValueError(
            f"bad robot name {robot!r}: expected 1-63 letters, digits, '_', '-', '.', "
            f"starting with a letter or digit, and not one of {sorted(_RESERVED)}"
        )
    return robot


def _robot_key(robot: str, *rest: str) -> str:
    return "/".join((ROOT, check_robot(robot), *rest))


def prediction(robot: str) -> str:
    return _robot_key(robot, "edge", "prediction")


def status(robot: str) -> str:
    return _robot_key(robot, "edge", "status")


def event(robot: str) -> str:
    return _robot_key(robot, "edge", "event")


def events(robot: str) -> str:
    """Queryable on the edge: its recent events again (for a service that missed them while down)."""
    return _robot_key(robot, "edge", "events")


def cmd(robot: str) -> str:
    return _robot_key(robot, "edge", "cmd")


def edge_alive(robot: str) -> str:
    return _robot_key(robot, "edge", "alive")


def cmd_vel(robot: str) -> str:
    return _robot_key(robot, "drive", "cmd_vel")


def guide(robot: str) -> str:
    return _robot_key(robot, "edge", "guide")


def announce(robot: str) -> str:
    return _robot_key(robot, "guide", "announce")


def mission_request(robot: str) -> str:
    return _robot_key(robot, "mission", "request")


def telemetry(robot: str, kind: str) -> str:
    if kind not in TELEMETRY_KINDS:
        raise ValueError(f"unknown telemetry kind {kind!r}: expected one of {', '.join(TELEMETRY_KINDS)}")
    return _robot_key(robot, "telemetry", kind)


def telemetry_all(robot: str) -> str:
    return _robot_key(robot, "telemetry", "**")


FLEET_TELEMETRY = f"{ROOT}/fleet/telemetry"
MAP = f"{ROOT}/map"
OFFBOARD_ALIVE = f"{ROOT}/offboard/alive"

# Wildcards: one subscription for every robot.
ANY_PREDICTION = f"{ROOT}/*/edge/prediction"
ANY_STATUS = f"{ROOT}/*/edge/status"
ANY_EVENT = f"{ROOT}/*/edge/event"
ANY_EDGE_ALIVE = f"{ROOT}/*/edge/alive"
ANY_MISSION_REQUEST = f"{ROOT}/*/mission/request"
ANY_TELEMETRY = f"{ROOT}/*/telemetry/**"
ANY_ANNOUNCE = f"{ROOT}/*/guide/announce"


def robot_of(key: str) -> str:
    """The robot name in a per-robot key (``hallnav/<r>/...``); ValueError otherwise."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a per-robot hallnav key: {key!r}")
    return check_robot(parts[1])


def telemetry_kind_of(key: str) -> str:
    """The telemetry kind (``pose`` …) of a telemetry key."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[2] != "telemetry" or parts[3] not in TELEMETRY_KINDS:
        raise ValueError(f"not a telemetry key: {key!r}")
    return parts[3]
