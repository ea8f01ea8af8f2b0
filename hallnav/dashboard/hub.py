"""The dashboard's state: the latest value of every telemetry key, and what each browser has seen (pure).

Zenoh callbacks ``put`` into a ``Hub`` (a dict under a lock: they hand off and
return, STYLE.md 5); the server's one broadcast task asks ``frame_since`` for a
browser's delta ten times a second. Values are coalesced per topic: a browser
that falls behind gets the latest value of each topic it missed, never a
backlog, so neither the server's memory nor a browser's queue grows with the
number of robots or with a slow link.

Topics are ``<robot>/<kind>`` (``r1/pose`` ...), ``fleet`` and ``map``. Each
value is kept as the JSON text it arrived as (decoded once to check it), so a
delta is built by joining strings: nothing is re-encoded per browser.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from hallnav.shared import keys

MAX_PAYLOAD = 256 * 1024          # a telemetry value larger than this is refused (a fleet line of 4096 robots fits)
MAX_TOPICS = 4 * 4096 + 2         # 4096 robots' four kinds, fleet and map: beyond it new topics are refused


def topic_of(key: str) -> str:
    """The hub topic of a telemetry key; ValueError naming the key if it is not one."""
    key = str(key)
    if key == keys.FLEET_TELEMETRY:
        return "fleet"
    if key == keys.MAP:
        return "map"
    return f"{keys.robot_of(key)}/{keys.telemetry_kind_of(key)}"


@dataclass
class Stats:
    received: int = 0
    refused: int = 0               # malformed or oversized payloads, unknown keys
    last_problem: str = ""
    by_problem: dict[str, int] = field(default_factory=dict)


class Hub:
    """Latest JSON value per topic, each stamped with a sequence number of the change."""

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self._lock = threading.Lock()
        # topic -> (seq, json text, arrival time); ordered by seq (a changed topic moves to the end)
        self._values: collections.OrderedDict[str, tuple[int, str, float]] = collections.OrderedDict()
        self._seq = 0
        self._clock = clock
        self.stats = Stats()

    @property
    def seq(self) -> int:
        return self._seq

    def put_payload(self, key: str, payload: bytes) -> bool:
        """A Zenoh sample's key and payload: checked, then stored. Never raises (callbacks call it)."""
        try:
            topic = topic_of(key)
            if len(payload) > MAX_PAYLOAD:
                raise ValueError(f"payload of {len(payload)} bytes, over {MAX_PAYLOAD}")
            value = json.loads(payload)
            if not isinstance(value, dict):
                raise ValueError(f"expected a JSON object, got {type(value).__name__}")
            if topic not in ("fleet", "map") and value.get("robot") != topic.split("/")[0]:
                raise ValueError(f"robot {value.get('robot')!r:.40} does not match the key")
            text = payload.decode("utf-8") if topic != "map" else json.dumps(value, separators=(",", ":"))
        except (ValueError, UnicodeDecodeError) as exc:
            self._refuse(str(key), exc)
            return False
        return self.put(topic, text)

    def put(self, topic: str, text: str) -> bool:
        """Store ``text`` (a JSON object) as the latest value of ``topic``."""
        now = self._clock()
        with self._lock:
            if topic not in self._values and len(self._values) >= MAX_TOPICS:
                self.stats.refused += 1
                self.stats.last_problem = f"{topic}: over {MAX_TOPICS} topics"
                return False
            self._seq += 1
            self._values[topic] = (self._seq, text, now)
            self._values.move_to_end(topic)
            self.stats.received += 1
        return True

    def _refuse(self, key: str, exc: Exception) -> None:
        with self._lock:
            self.stats.refused += 1
            self.stats.last_problem = f"{key[:80]}: {exc}"[:200]
            kind = type(exc).__name__
            self.stats.by_problem[kind] = self.stats.by_problem.get(kind, 0) + 1

    def changes_since(self, since: int) -> tuple[int, list[tuple[str, str]]]:
        """(current seq, [(topic, json text)] of the topics changed after ``since``), oldest change first."""
        with self._lock:
            out = []
            for topic in reversed(self._values):
                seq, text, _ = self._values[topic]
                if seq <= since:
                    break
                out.append((topic, text))
            return self._seq, out[::-1]

    def frame_since(self, since: int, kind: str = "delta", extra: str = "") -> tuple[int, str | None]:
        """(current seq, a JSON frame of the changes after ``since``, or None when there are none).

        The frame is ``{"type": kind, "seq": N, "t": unix, "values": {topic: value, ...}}``: topics are
        key chunks (robot names are restricted by ``keys.check_robot``), so they need no escaping."""
        seq, changes = self.changes_since(since)
        if not changes and kind == "delta":
            return seq, None
        values = ",".join(f'"{topic}":{text}' for topic, text in changes)
        return seq, f'{{"type":"{kind}","seq":{seq},"t":{self._clock():.3f}{extra},"values":{{{values}}}}}'

    def get(self, topic: str) -> dict | None:
        with self._lock:
            entry = self._values.get(topic)
        return json.loads(entry[1]) if entry else None

    def robots(self) -> set[str]:
        """Every robot with telemetry here, or named in the fleet line."""
        with self._lock:
            names = {t.split("/")[0] for t in self._values if "/" in t}
            fleet = self._values.get("fleet")
        if fleet is not None:
            try:
                names.update(r["robot"] for r in json.loads(fleet[1]).get("robots", []) if isinstance(r, dict))
            except (ValueError, TypeError, KeyError):
                pass
        return names

    def topics(self) -> int:
        with self._lock:
            return len(self._values)
