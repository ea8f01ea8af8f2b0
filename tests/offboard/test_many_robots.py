"""The mission service under many robots (issue #28): what keeps its loop short and its hand-off cheap.

Telemetry of robots that appear together is spread over the period, latency
quantiles come from a window kept sorted, the inbox hands items over in order
and wakes a waiting loop, a key's robot name is checked once, and what the
callbacks keep per robot does not outgrow the robots the core knows.
"""

from __future__ import annotations

import collections
import random
import threading
import time
from types import SimpleNamespace

from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.effects import Now, Publish
from hallnav.offboard.intake import KNOWN_KEYS, Inbox, Intake
from hallnav.offboard.mission import Missions
from hallnav.offboard.store import Store
from hallnav.offboard.telemetry import Window, percentile
from hallnav.shared import keys
from hallnav.shared.messages import Event

T0 = Now(mono=1000.0, wall=1_700_000_000.0)


def test_robots_that_appear_together_publish_their_telemetry_spread_over_the_period(tmp_path, small_map):
    cfg = OffboardConfig(map="unused", db=str(tmp_path / "o.db"), telemetry_hz=2.0, max_robots=200)
    store = Store(cfg.db)
    try:
        core = Missions(cfg, small_map, store, T0)
        for i in range(200):
            core.on_alive(f"r{i}", True, T0)
        first = [e for e in core.tick(T0) if isinstance(e, Publish)]
        assert len(first) == 4 * 200   # a new robot's values go out at once
        per_tick: collections.Counter = collections.Counter()
        for step in range(1, 201):     # 2 s in 10 ms ticks: four periods
            now = T0.after(step * 0.01)
            per_tick[step] = sum(isinstance(e, Publish) for e in core.tick(now))
        assert sum(per_tick.values()) == 4 * 200 * 4   # every robot, every period: still 2 Hz
        assert max(per_tick.values()) <= 4 * 200 // 10   # not all in one tick (before: 800 at once)
    finally:
        store.close()


def test_the_latency_window_gives_the_quantiles_of_its_last_values():
    rng = random.Random(3)
    window, values = Window(50), []
    assert window.quantile(0.5) is None
    for _ in range(500):
        value = rng.choice([rng.random() * 100, 7.0, 0.0])   # repeats: the oldest of equals must leave
        window.append(value)
        values.append(value)
        for q in (0.0, 0.5, 0.99, 1.0):
            assert window.quantile(q) == percentile(values[-50:], q)
    assert list(window) == values[-50:] and len(window) == 50


def test_the_inbox_keeps_order_and_wakes_a_waiting_loop():
    inbox = Inbox()
    assert inbox.pop() is None
    t = time.monotonic()
    assert inbox.wait(0.05) is False and time.monotonic() - t >= 0.04   # empty: it waited
    for i in range(3):
        inbox.put(("x", i))
    assert inbox.wait(10.0) is True and len(inbox) == 3   # not empty: no wait at all
    assert [inbox.pop() for _ in range(4)] == [("x", 0), ("x", 1), ("x", 2), None]

    woke = []

    def loop() -> None:
        woke.append(inbox.wait(10.0))
        woke.append(time.monotonic())

    thread = threading.Thread(target=loop)
    thread.start()
    time.sleep(0.05)
    put_at = time.monotonic()
    inbox.put(("y",))
    thread.join(5.0)
    assert woke[0] is True and woke[1] - put_at < 1.0 and inbox.pop() == ("y",)


def test_many_threads_put_nothing_is_lost():
    inbox = Inbox()

    def producer(n: int) -> None:
        for i in range(2000):
            inbox.put((n, i))

    threads = [threading.Thread(target=producer, args=(n,)) for n in range(4)]
    for thread in threads:
        thread.start()
    got: list = []
    while len(got) < 8000:
        inbox.wait(1.0)
        item = inbox.pop()
        while item is not None:
            got.append(item)
            item = inbox.pop()
    for thread in threads:
        thread.join()
    for n in range(4):   # each producer's items in the order it put them
        assert [i for m, i in got if m == n] == list(range(2000))


class _Core:
    def admits(self, robot: str) -> bool:
        return True


def test_a_keys_robot_is_checked_once_and_bad_or_foreign_keys_never_remembered(tmp_path):
    cfg = OffboardConfig(map="unused", db=str(tmp_path / "o.db"), robots=["r1", "r2"])
    inbox = Inbox()
    intake = Intake(cfg, _Core(), None, inbox)  # type: ignore[arg-type]  # robot_of uses neither
    assert intake.robot_of(keys.prediction("r1"), "prediction") == "r1"
    assert intake.robot_of(keys.prediction("r1"), "prediction") == "r1"   # remembered
    assert intake.robot_of(keys.prediction("r3"), "prediction") is None   # not in the config's list
    assert intake.robot_of("hallnav/bad name/edge/prediction", "prediction") is None
    assert inbox.pop() == ("bad", None, "prediction", "bad robot name in key 'hallnav/bad name/edge/prediction'")
    assert intake.robot_of("hallnav/bad name/edge/prediction", "prediction") is None   # counted every time
    assert inbox.pop() is not None and inbox.pop() is None
    assert set(intake._robot_of_key.values()) == {"r1"}


def test_the_remembered_keys_are_bounded(tmp_path):
    cfg = OffboardConfig(map="unused", db=str(tmp_path / "o.db"))
    intake = Intake(cfg, _Core(), None, Inbox())  # type: ignore[arg-type]
    for i in range(KNOWN_KEYS + 100):
        assert intake.robot_of(keys.status(f"r{i}"), "status") == f"r{i}"
    assert len(intake._robot_of_key) == KNOWN_KEYS


def _sample(key: str, payload: bytes) -> SimpleNamespace:
    """What the intake reads of a Zenoh sample: its key and its payload's bytes."""
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))


def test_event_numbers_are_kept_only_for_robots_the_core_still_knows(tmp_path, small_map):
    """A sender cycling through valid names, each forgotten after forget_after_s, leaves no trace."""
    cfg = OffboardConfig(map="unused", db=str(tmp_path / "o.db"), max_robots=5, forget_after_s=30.0)
    store = Store(cfg.db)
    try:
        now = T0
        core = Missions(cfg, small_map, store, now)
        inbox = Inbox()
        intake = Intake(cfg, core, store, inbox)
        on_event = intake.message(Event, "event")

        def event(robot: str, seq: int) -> None:
            message = Event(robot=robot, t_ns=1, kind="paused", seq=seq, boot=7)
            on_event(_sample(keys.event(robot), message.pack()))
            core.on_event(message, now)   # the loop's part: the core hears of the robot

        core.on_alive("r1", True, now)   # alive: never forgotten
        event("r1", 1)
        for i in range(300):
            event(f"fake{i}", 1)
            if i % 4 == 3:               # the table is full: time passes, the silent fakes are forgotten
                now = now.after(cfg.forget_after_s + 1.0)
                core.tick(now)
        assert len(core.robots) <= cfg.max_robots
        assert len(intake._last_event) <= 2 * cfg.max_robots + 1   # before: 301, one per name ever seen
        assert intake._last_event["r1"] == (7, 1)
        while inbox.pop() is not None:
            pass
        event("r1", 3)                   # r1's numbers survived: a gap is still seen and asked for
        assert ("replay", "r1") in [inbox.pop() for _ in range(len(inbox))]
    finally:
        store.close()
