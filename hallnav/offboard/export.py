"""``hallnav offboard export-mcap``: the mission log (SQLite) as an MCAP file, for Foxglove and scripts.

Usage::

    hallnav offboard export-mcap --db /var/lib/hallnav/offboard.db -o missions.mcap
    hallnav offboard export-mcap --db offboard.db -o r1.mcap --robot r1 --since 2026-05-01T08:00

Channels, all JSON with a JSON schema, at the times the log has for them:

    /offboard/missions   hallnav.Mission          each mission as the log holds it (its last state), at the
                                                  time it was last updated (``created`` is in the message)
    /<r>/event           hallnav.Event            every edge event of robot r, at the edge's t_ns
                                                  (publish time: when the service received it); the same
                                                  schema as an edge recording's, so the two line up
    /offboard/commands   hallnav.OperatorCommand  every operator command and what it got back, at its time

The database is opened read-only: a running service is not disturbed. The file is written as
``OUT.part`` and renamed when complete.
"""

from __future__ import annotations

import json
import sqlite3
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hallnav.shared.mcaplog import McapLog
from hallnav.shared.messages import EVENT_KINDS

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_NULL_STR = {"type": ["string", "null"]}
_NULL_INT = {"type": ["integer", "null"]}

MISSION_SCHEMA = {
    "title": "hallnav.Mission", "type": "object",
    "properties": {
        "id": _STR, "robot": _STR, "dest": _STR, "dest_hallway": _INT, "stop_at": {"type": ["number", "null"]},
        "state": _STR, "step": _INT, "replans": _INT, "reason": _STR, "created": _NUM, "updated": _NUM,
        "steps": {"type": "array", "items": {"type": "object", "properties": {
            "hallway": _INT, "turn": _STR, "stop_at": {"type": ["number", "null"]}}}},
    },
    "required": ["id", "robot", "state", "steps", "created", "updated"],
}
EVENT_SCHEMA = {
    "title": "hallnav.Event", "type": "object",
    "properties": {"robot": _STR, "t_ns": _INT, "kind": {"type": "string", "enum": list(EVENT_KINDS)},
                   "detail": _STR, "mission": _NULL_STR, "hallway": _NULL_INT, "seq": _INT, "boot": _INT,
                   "received": _NUM},
    "required": ["robot", "t_ns", "kind"],
}
COMMAND_SCHEMA = {
    "title": "hallnav.OperatorCommand", "type": "object",
    "properties": {"t": _NUM, "robot": _STR, "op": _STR, "args": {"type": "object"}, "sender": _STR,
                   "code": {**_STR, "description": "the reply's code: ok, no_route, refused, ..."}, "reason": _STR},
    "required": ["t", "robot", "op", "code"],
}
TABLES = ("missions", "events", "commands")


class ExportError(ValueError):
    """A mission log that cannot be exported; one line naming the file."""


def parse_time(text: str) -> float:
    """``--since`` / ``--until``: Unix seconds, or an ISO 8601 time (UTC unless it says otherwise)."""
    try:
        return float(text)
    except ValueError:
        pass
    try:
        t = datetime.fromisoformat(text)
    except ValueError:
        raise ExportError(f"time {text!r}: expected Unix seconds or an ISO 8601 time like 2026-05-01T08:00") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return t.timestamp()


def _open(db: Path) -> sqlite3.Connection:
    if not db.is_file():
        raise ExportError(f"{db}: no such mission log")
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10.0)
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise ExportError(f"{db}: not a SQLite mission log ({exc})") from None
    missing = [t for t in TABLES if t not in names]
    if missing:
        conn.close()
        raise ExportError(f"{db}: not a hallnav mission log (no table {missing[0]!r})")
    return conn


def export_mcap(db: str | Path, out: str | Path, robot: str | None = None, since: float | None = None,
                until: float | None = None) -> dict[str, int]:
    """Write the log ``db`` to the MCAP file ``out``; returns the messages written per topic."""
    db = Path(db)
    conn = _open(db)
    lo = -1e18 if since is None else since
    hi = 1e18 if until is None else until
    where_robot = "" if robot is None else " AND robot = ?"
    extra: tuple[Any, ...] = () if robot is None else (robot,)
    try:
        with McapLog(out, profile="") as log:
            log.metadata("hallnav", {"format": "hallnav-mission-log", "version": "1", "db": str(db),
                                     "exported_ns": str(time.time_ns()), "robot": robot or "",
                                     "since": "" if since is None else str(since),
                                     "until": "" if until is None else str(until)})
            missions = log.json_channel("/offboard/missions", "hallnav.Mission", MISSION_SCHEMA)
            commands = log.json_channel("/offboard/commands", "hallnav.OperatorCommand", COMMAND_SCHEMA)
            rows = conn.execute(
                "SELECT id, robot, dest, dest_hallway, stop_at, state, steps, step, replans, reason, created, "
                f"updated FROM missions WHERE updated >= ? AND updated <= ?{where_robot} ORDER BY updated",
                (lo, hi, *extra))
            for (mid, r, dest, dest_h, stop_at, state, steps, step, replans, reason, created, updated) in rows:
                log.write_json(missions, _ns(updated), {
                    "id": mid, "robot": r, "dest": dest, "dest_hallway": dest_h, "stop_at": stop_at, "state": state,
                    "steps": _json(steps, []), "step": step, "replans": replans, "reason": reason,
                    "created": created, "updated": updated})
            rows = conn.execute(
                "SELECT robot, t_ns, kind, mission, hallway, seq, detail, received, boot FROM events "
                f"WHERE t_ns >= ? AND t_ns <= ?{where_robot} ORDER BY t_ns, n",
                (int(max(lo, 0) * 1e9), int(min(hi, 9e9) * 1e9), *extra))
            channels: dict[str, int] = {}
            for (r, t_ns, kind, mission, hallway, seq, detail, received, boot) in rows:
                if r not in channels:
                    channels[r] = log.json_channel(f"/{r}/event", "hallnav.Event", EVENT_SCHEMA)
                log.write_json(channels[r], int(t_ns), {
                    "robot": r, "t_ns": int(t_ns), "kind": kind, "detail": detail, "mission": mission,
                    "hallway": hallway, "seq": seq, "boot": boot, "received": received}, publish_ns=_ns(received))
            rows = conn.execute(
                f"SELECT t, robot, op, args, sender, code, reason FROM commands WHERE t >= ? AND t <= ?{where_robot} "
                "ORDER BY t, n", (lo, hi, *extra))
            for (t, r, op, args, sender, code, reason) in rows:
                log.write_json(commands, _ns(t), {"t": t, "robot": r, "op": op, "args": _json(args, {}),
                                                  "sender": sender, "code": code, "reason": reason})
            counts = dict(log.counts)
    except sqlite3.DatabaseError as exc:
        Path(f"{out}.part").unlink(missing_ok=True)
        raise ExportError(f"{db}: cannot read the mission log ({exc})") from None
    except BaseException:
        Path(f"{out}.part").unlink(missing_ok=True)   # nothing written half
        raise
    finally:
        conn.close()
    return counts


def _ns(t: float) -> int:
    return max(0, int(round(float(t) * 1e9)))


def _json(text: str, default: Any) -> Any:
    try:
        return json.loads(text)
    except (TypeError, json.JSONDecodeError):
        return default
