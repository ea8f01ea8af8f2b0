"""The mission service's Zenoh callbacks: decode, count what is bad, hand off. Nothing else.

Every callback of ``service.MissionService`` is here. Each one turns a sample,
query or reply into an inbox item for the service's loop (a bad payload into a
``bad`` item the core counts), and never raises: a Zenoh callback must not
block or fail. Edge events are the one exception to "only hand off": they go
to the SQLite writer first, so an event is on disk before the loop acts on it.

The hand-off is an ``Inbox``: a deque that the callback threads append to and
the loop pops from, with an Event that wakes the loop only when it may be
asleep. (``queue.Queue`` took a lock and notified a condition per item, and
the loop and every callback thread contended for that lock.)
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from hallnav.offboard import requests
from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.effects import Request
from hallnav.offboard.mission import Missions
from hallnav.offboard.store import Store
from hallnav.shared import keys
from hallnav.shared.messages import Ack, DecodeError, EdgeStatus, Event, MissionRequest, Prediction
from hallnav.shared.session import payload_bytes

KNOWN_KEYS = 16384   # keys (4 a robot) with a checked, allowed robot name kept; others are checked each time


class Inbox:
    """The loop's input: many threads ``put``, one loop ``wait``s and ``pop``s, in order."""

    def __init__(self) -> None:
        self._items: collections.deque = collections.deque()   # append and popleft are atomic
        self._ready = threading.Event()

    def put(self, item: tuple) -> None:
        self._items.append(item)
        if not self._ready.is_set():   # the loop may be asleep: wake it (set only then: it takes a lock)
            self._ready.set()

    def wait(self, timeout: float) -> bool:
        """Until an item is there (True at once if one is), at most ``timeout`` seconds."""
        if self._items:
            return True
        self._ready.clear()
        if self._items:            # put between the check and the clear: it may have seen the flag still set
            return True
        return self._ready.wait(timeout)

    def pop(self) -> tuple | None:
        """The oldest item, or None if there is none."""
        try:
            return self._items.popleft()
        except IndexError:
            return None

    def __len__(self) -> int:
        return len(self._items)


class Intake:
    """The callbacks of one service: its config, core (read only: who is admitted), store and loop inbox."""

    def __init__(self, cfg: OffboardConfig, core: Missions, store: Store, inbox: Inbox):
        self.cfg, self.core, self.store, self.inbox = cfg, core, store, inbox
        # robot -> (boot, seq) of its newest live event, for the robots the core knows (``_remember``)
        self._last_event: dict[str, tuple[int, int]] = {}
        # key -> its robot, for keys already checked and allowed: the name check (a regex) once per key,
        # not once per message. Bounded, so that hostile names cannot grow it; the config does not change.
        self._robot_of_key: dict[str, str] = {}

    def robot_of(self, key: str, what: str) -> str | None:
        robot = self._robot_of_key.get(key)
        if robot is not None:
            return robot
        try:
            robot = keys.robot_of(key)
        except ValueError:
            self.inbox.put(("bad", None, what, f"bad robot name in key {key!r}"))
            return None
        if not self.cfg.allows(robot):
            return None
        if len(self._robot_of_key) < KNOWN_KEYS:
            self._robot_of_key[key] = robot
        return robot

    def message(self, cls: type[Prediction | EdgeStatus | Event], what: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            robot = self.robot_of(str(sample.key_expr), what)
            if robot is None:
                return
            try:
                message = cls.unpack(payload_bytes(sample))
            except DecodeError as exc:
                self.inbox.put(("bad", robot, what, str(exc)))
                return
            if message.robot != robot:
                self.inbox.put(("bad", robot, what, f"{cls.__name__}.robot: {message.robot!r} on the key of {robot!r}"))
            elif isinstance(message, Event):
                if self.core.admits(robot):        # a robot beyond max_robots writes nothing
                    self.store.add_event(message)  # persisted, then forwarded to the loop
                    boot, seq = self._last_event.get(robot, (message.boot, message.seq - 1))
                    if message.boot and boot == message.boot and message.seq > seq + 1:
                        self.inbox.put(("replay", robot))   # a gap: ask the edge for what we missed
                    if message.boot != boot or message.seq > seq:
                        self._remember(robot, message.boot, message.seq)
                else:
                    self.inbox.put(("event_refused", robot))
            else:
                self.inbox.put((what, robot, message))
        return callback

    def _remember(self, robot: str, boot: int, seq: int) -> None:
        """Note ``robot``'s newest event; past twice ``max_robots`` names, drop those the core forgot.

        Any valid name is admitted while there is room, and the core forgets silent robots, so a sender
        cycling through names would otherwise grow this without end."""
        self._last_event[robot] = (boot, seq)
        if len(self._last_event) > 2 * self.cfg.max_robots:
            known = self.core.robots   # the loop thread changes it: one lookup at a time, no iteration
            for name in [n for n in list(self._last_event) if n not in known and n != robot]:
                self._last_event.pop(name, None)

    def request(self, query: Any) -> None:
        payload = payload_bytes(query)
        ctx = Request(query, payload.lstrip(b" \t\r\n")[:1] == b"{", None)
        robot = requests.FLEET_ROBOT  # the robot a bad request is counted against, if its key has none
        try:
            robot = keys.robot_of(str(query.key_expr))
            ctx.request = MissionRequest.decode(payload)
            if ctx.request.robot != robot:
                raise DecodeError("MissionRequest", "robot", f"{ctx.request.robot!r} on the key of {robot!r}")
        except (DecodeError, ValueError) as exc:
            ctx.request = None
            self.inbox.put(("bad_request", ctx, robot, str(exc)))
            return
        self.inbox.put(("request", ctx))

    def alive(self, sample: Any) -> None:
        robot = self.robot_of(str(sample.key_expr), "alive")
        if robot is not None:
            self.inbox.put(("alive", robot, sample.kind == zenoh.SampleKind.PUT))
            if sample.kind == zenoh.SampleKind.PUT:
                self.inbox.put(("replay", robot))   # it (or we) may have been away: fetch what we missed

    def ack(self, token: str, reply: Any) -> None:
        if reply.ok is None:
            self.inbox.put(("ack", token, None, f"edge error: {payload_bytes(reply.err)[:200]!r}"))
            return
        try:
            ack = Ack.unpack(payload_bytes(reply.ok))
        except DecodeError as exc:
            self.inbox.put(("ack", token, None, f"bad ack from the edge: {exc}"))
            return
        self.inbox.put(("ack", token, ack, ""))
