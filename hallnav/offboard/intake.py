"""The mission service's Zenoh callbacks: decode, count what is bad, hand off. Nothing else.

Every callback of ``service.MissionService`` is here. Each one turns a sample,
query or reply into a queue item for the service's loop (a bad payload into a
``bad`` item the core counts), and never raises: a Zenoh callback must not
block or fail. Edge events are the one exception to "only hand off": they go
to the SQLite writer first, so an event is on disk before the loop acts on it.
"""

from __future__ import annotations

import queue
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


class Intake:
    """The callbacks of one service: its config, core (read only: who is admitted), store and loop queue."""

    def __init__(self, cfg: OffboardConfig, core: Missions, store: Store, loop: queue.Queue):
        self.cfg, self.core, self.store, self.queue = cfg, core, store, loop
        self._last_event: dict[str, tuple[int, int]] = {}   # robot -> (boot, seq) of its newest live event

    def robot_of(self, key: str, what: str) -> str | None:
        try:
            robot = keys.robot_of(key)
        except ValueError:
            self.queue.put(("bad", None, what, f"bad robot name in key {key!r}"))
            return None
        return robot if self.cfg.allows(robot) else None

    def message(self, cls: type[Prediction | EdgeStatus | Event], what: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            robot = self.robot_of(str(sample.key_expr), what)
            if robot is None:
                return
            try:
                message = cls.unpack(payload_bytes(sample))
            except DecodeError as exc:
                self.queue.put(("bad", robot, what, str(exc)))
                return
            if message.robot != robot:
                self.queue.put(("bad", robot, what, f"{cls.__name__}.robot: {message.robot!r} on the key of {robot!r}"))
            elif isinstance(message, Event):
                if self.core.admits(robot):        # a robot beyond max_robots writes nothing
                    self.store.add_event(message)  # persisted, then forwarded to the loop
                    boot, seq = self._last_event.get(robot, (message.boot, message.seq - 1))
                    if message.boot and boot == message.boot and message.seq > seq + 1:
                        self.queue.put(("replay", robot))   # a gap: ask the edge for what we missed
                    if message.boot != boot or message.seq > seq:
                        self._last_event[robot] = (message.boot, message.seq)
                else:
                    self.queue.put(("event_refused", robot))
            else:
                self.queue.put((what, robot, message))
        return callback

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
            self.queue.put(("bad_request", ctx, robot, str(exc)))
            return
        self.queue.put(("request", ctx))

    def alive(self, sample: Any) -> None:
        robot = self.robot_of(str(sample.key_expr), "alive")
        if robot is not None:
            self.queue.put(("alive", robot, sample.kind == zenoh.SampleKind.PUT))
            if sample.kind == zenoh.SampleKind.PUT:
                self.queue.put(("replay", robot))   # it (or we) may have been away: fetch what we missed

    def ack(self, token: str, reply: Any) -> None:
        if reply.ok is None:
            self.queue.put(("ack", token, None, f"edge error: {payload_bytes(reply.err)[:200]!r}"))
            return
        try:
            ack = Ack.unpack(payload_bytes(reply.ok))
        except DecodeError as exc:
            self.queue.put(("ack", token, None, f"bad ack from the edge: {exc}"))
            return
        self.queue.put(("ack", token, ack, ""))
