"""The mission service's SQLite log: missions, edge events, operator commands.

One writer thread owns the connection (SQLite allows one writer at a time and
a connection must stay in its thread). Everybody else hands it work:

- ``add_event`` comes straight from the Zenoh event callback's hand-off
  path; the writer commits it and only then passes it on to the service
  loop (``forward``), so an event the service acted on is always on disk,
  and a SIGKILL loses at most what had not been committed yet (milliseconds).
- ``save_mission(..., wait=True)`` returns once the row is committed: the
  service commits a mission before it tells the operator "ok".

WAL journal with ``synchronous=NORMAL``: a commit survives the process being
killed (the WAL is in the OS); only a power cut can lose the last commits.
"""

from __future__ import annotations

import json
import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hallnav.shared.messages import Event, RouteStep

log = logging.getLogger(__name__)

SCHEMA = """
CREATE TABLE IF NOT EXISTS missions (
    id TEXT PRIMARY KEY,
    robot TEXT NOT NULL,
    dest TEXT NOT NULL,
    dest_hallway INTEGER NOT NULL,
    stop_at REAL,
    state TEXT NOT NULL,
    steps TEXT NOT NULL,          -- JSON list of RouteStep dicts
    step INTEGER NOT NULL,
    replans INTEGER NOT NULL,
    reason TEXT NOT NULL,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS missions_robot ON missions (robot, updated);
CREATE TABLE IF NOT EXISTS events (
    n INTEGER PRIMARY KEY AUTOINCREMENT,
    robot TEXT NOT NULL,
    t_ns INTEGER NOT NULL,
    kind TEXT NOT NULL,
    mission TEXT,
    hallway INTEGER,
    seq INTEGER NOT NULL,
    detail TEXT NOT NULL,
    received REAL NOT NULL,
    boot INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS commands (
    n INTEGER PRIMARY KEY AUTOINCREMENT,
    t REAL NOT NULL,
    robot TEXT NOT NULL,
    op TEXT NOT NULL,
    args TEXT NOT NULL,
    sender TEXT NOT NULL,
    code TEXT NOT NULL,
    reason TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS closed_hallways (
    hallway INTEGER PRIMARY KEY,
    t REAL NOT NULL
);
"""


@dataclass
class MissionRow:
    id: str
    robot: str
    dest: str
    dest_hallway: int
    stop_at: float | None
    state: str
    steps: tuple[RouteStep, ...]
    step: int
    replans: int
    reason: str = ""
    created: float = field(default_factory=time.time)
    updated: float = field(default_factory=time.time)


def _connect(path: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(str(path), timeout=10.0, isolation_level=None, check_same_thread=True)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    return conn


def _steps_json(steps: tuple[RouteStep, ...]) -> str:
    return json.dumps([s.to_dict() for s in steps])


def _steps_from(text: str) -> tuple[RouteStep, ...]:
    return tuple(RouteStep.from_dict(d, nested=True) for d in json.loads(text))


class Store:
    """The SQLite file; reads at open, writes through the writer thread."""

    def __init__(self, path: str | Path, forward: Callable[[Event], None] | None = None):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            conn = _connect(self.path)
        except (OSError, sqlite3.Error) as exc:
            raise RuntimeError(f"cannot open mission database {self.path}: {exc}") from None
        try:
            conn.executescript(SCHEMA)
            columns = {row[1] for row in conn.execute("PRAGMA table_info(events)")}
            if "boot" not in columns:   # a log written before events were named (boot, seq)
                conn.execute("ALTER TABLE events ADD COLUMN boot INTEGER NOT NULL DEFAULT 0")
            # An event sent live and again after an outage is stored once.
            conn.execute("CREATE UNIQUE INDEX IF NOT EXISTS events_once ON events (robot, boot, seq) WHERE boot > 0")
        finally:
            conn.close()
        self._forward = forward or (lambda event: None)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="hallnav-db", daemon=True)
        self._stopped = threading.Event()
        self.events_written = 0
        self.errors = 0
        self._thread.start()

    # reads (any thread; own short-lived connection) ------------------------
    def active_missions(self, states: tuple[str, ...]) -> list[MissionRow]:
        """The newest mission of each robot, if it is in one of ``states``."""
        conn = _connect(self.path)
        try:
            rows = conn.execute(
                "SELECT id, robot, dest, dest_hallway, stop_at, state, steps, step, replans, reason, created, updated "
                "FROM missions m WHERE updated = (SELECT MAX(updated) FROM missions WHERE robot = m.robot)"
            ).fetchall()
        finally:
            conn.close()
        out = []
        for r in rows:
            if r[5] in states:
                out.append(MissionRow(r[0], r[1], r[2], r[3], r[4], r[5], _steps_from(r[6]),
                                      r[7], r[8], r[9], r[10], r[11]))
        return out

    def last_event(self, robot: str) -> tuple[int, int]:
        """(boot, seq) of the newest stored event of ``robot`` that names itself; (0, 0) if none."""
        conn = _connect(self.path)
        try:
            row = conn.execute("SELECT boot, MAX(seq) FROM events WHERE robot = ? AND boot = "
                               "(SELECT MAX(boot) FROM events WHERE robot = ?)", (robot, robot)).fetchone()
        finally:
            conn.close()
        return (int(row[0]), int(row[1])) if row and row[0] else (0, 0)

    def in_junction(self, robot: str) -> bool:
        """Whether ``robot``'s last stored junction event left it inside an intersection (turning)."""
        conn = _connect(self.path)
        try:
            row = conn.execute("SELECT kind FROM events WHERE robot = ? AND kind IN ('intersection', 'turn_start', "
                               "'turn_done', 'mission_started', 'arrived', 'canceled') ORDER BY n DESC LIMIT 1",
                               (robot,)).fetchone()
        finally:
            conn.close()
        return row is not None and row[0] in ("intersection", "turn_start")

    def closed_hallways(self) -> set[int]:
        conn = _connect(self.path)
        try:
            return {row[0] for row in conn.execute("SELECT hallway FROM closed_hallways")}
        finally:
            conn.close()

    def query(self, sql: str, params: tuple = ()) -> list[tuple]:
        """A read for tools and tests (``hallnav`` never needs it at run time)."""
        conn = _connect(self.path)
        try:
            return conn.execute(sql, params).fetchall()
        finally:
            conn.close()

    # writes ------------------------------------------------------------------
    def add_event(self, event: Event) -> None:
        """Persist an edge event, then forward it to the service loop."""
        self._queue.put(("event", event, None))

    def save_mission(self, m: MissionRow, wait: bool = False) -> None:
        m.updated = max(time.time(), m.updated + 1e-6)
        params = (m.id, m.robot, m.dest, m.dest_hallway, m.stop_at, m.state, _steps_json(m.steps), m.step,
                  m.replans, m.reason, m.created, m.updated)
        self._write("INSERT OR REPLACE INTO missions VALUES (?,?,?,?,?,?,?,?,?,?,?,?)", params, wait)

    def add_command(self, robot: str, op: str, args: dict[str, Any], sender: str, code: str, reason: str) -> None:
        self._write("INSERT INTO commands (t, robot, op, args, sender, code, reason) VALUES (?,?,?,?,?,?,?)",
                    (time.time(), robot, op, json.dumps(args), sender, code, reason), False)

    def set_closed(self, hallway: int, closed: bool, wait: bool = True) -> None:
        if closed:
            self._write("INSERT OR REPLACE INTO closed_hallways VALUES (?, ?)", (hallway, time.time()), wait)
        else:
            self._write("DELETE FROM closed_hallways WHERE hallway = ?", (hallway,), wait)

    def _write(self, sql: str, params: tuple, wait: bool) -> None:
        done = threading.Event() if wait else None
        self._queue.put(("sql", (sql, params), done))
        if done is not None and not done.wait(10.0):
            raise RuntimeError(f"mission database {self.path} did not commit within 10 s")

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything handed over so far is committed."""
        done = threading.Event()
        self._queue.put(("sql", None, done))
        return done.wait(timeout)

    def close(self) -> None:
        if self._thread.is_alive():
            self._queue.put(("stop", None, None))
            self._thread.join(10.0)

    # the writer thread ---------------------------------------------------------
    def _run(self) -> None:
        conn = _connect(self.path)
        try:
            while True:
                batch = [self._queue.get()]
                while len(batch) < 2000:
                    try:
                        batch.append(self._queue.get_nowait())
                    except queue.Empty:
                        break
                stop = self._commit(conn, batch)
                if stop:
                    return
        finally:
            conn.close()

    def _commit(self, conn: sqlite3.Connection, batch: list) -> bool:
        stop = False
        events: list[Event] = []
        waiters: list[threading.Event] = []
        now = time.time()
        try:
            conn.execute("BEGIN")
            for kind, item, done in batch:
                if kind == "stop":
                    stop = True
                elif kind == "event":
                    cursor = conn.execute(
                        "INSERT OR IGNORE INTO events (robot, t_ns, kind, mission, hallway, seq, detail, received, "
                        "boot) VALUES (?,?,?,?,?,?,?,?,?)",
                        (item.robot, item.t_ns, item.kind, item.mission, item.hallway, item.seq, item.detail, now,
                         item.boot))
                    if cursor.rowcount == 1:   # not one stored already (sent live, then again after an outage)
                        events.append(item)
                elif item is not None:
                    conn.execute(*item)
                if done is not None:
                    waiters.append(done)
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            self.errors += 1
            log.error("mission database %s: write failed: %s", self.path, exc)
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
        self.events_written += len(events)
        for event in events:
            self._forward(event)
        for done in waiters:
            done.set()
        return stop
