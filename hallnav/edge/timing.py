"""One loop timer for the edge: per-stage wall time of every iteration.

The same numbers feed three readers: a warning when an iteration misses its
deadline, the EdgeStatus (frame rate, inference time, end-to-end latency) and
``hallnav bench edge``. Usage::

    timer = LoopTimer(deadline_s=0.1)
    while running:
        with timer.stage("capture"):
            frame = camera.read(timeout)
        with timer.stage("inference"):
            ...
        timer.end_iteration()
    timer.summary()["capture"]["p50_ms"]
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

import numpy as np

log = logging.getLogger(__name__)

STAGES = ("capture", "inference", "filters", "control", "publish")


class LoopTimer:
    """Rolling per-stage timings (milliseconds) over the last ``history`` iterations."""

    def __init__(self, deadline_s: float | None = None, history: int = 500,
                 clock: Callable[[], float] = time.perf_counter, warn_every_s: float = 5.0):
        self.deadline_s = deadline_s
        self.clock = clock
        self.history = history
        self.samples: dict[str, deque[float]] = {}
        self.totals: deque[float] = deque(maxlen=history)
        self.iteration_ends: deque[float] = deque(maxlen=50)
        self.iterations = 0
        self.missed = 0
        self._current: dict[str, float] = {}
        self._start: float | None = None
        self._warn_every_s = warn_every_s
        self._last_warn = -float("inf")

    def stage(self, name: str) -> _Stage:
        """``with timer.stage(name):`` adds the block's wall time to ``name`` (a plain object, not a
        generator-based context manager: the loop enters several a frame)."""
        return _Stage(self, name)

    def add(self, name: str, ms: float) -> None:
        """Record a duration measured elsewhere (e.g. inference in its worker)."""
        self._current[name] = self._current.get(name, 0.0) + ms

    def end_iteration(self) -> dict[str, float]:
        """Close the iteration; returns its stage times and warns on a missed deadline."""
        now = self.clock()
        total_ms = (now - self._start) * 1000.0 if self._start is not None else sum(self._current.values())
        current, self._current, self._start = self._current, {}, None
        for name, ms in current.items():
            self.samples.setdefault(name, deque(maxlen=self.history)).append(ms)
        self.totals.append(total_ms)
        self.iteration_ends.append(now)
        self.iterations += 1
        if self.deadline_s is not None and total_ms > self.deadline_s * 1000.0:
            self.missed += 1
            if now - self._last_warn >= self._warn_every_s:
                self._last_warn = now
                worst = max(current, key=lambda stage: current[stage]) if current else "?"
                log.warning("edge loop missed its %.0f ms deadline: %.1f ms "
                            "(slowest stage %s %.1f ms; %d missed so far)",
                            self.deadline_s * 1000.0, total_ms, worst, current.get(worst, 0.0), self.missed)
        current["total"] = total_ms
        return current

    def rate_hz(self) -> float:
        """Iterations per second over the recent window."""
        if len(self.iteration_ends) < 2:
            return 0.0
        span = self.iteration_ends[-1] - self.iteration_ends[0]
        return (len(self.iteration_ends) - 1) / span if span > 0 else 0.0

    def last(self, name: str, default: float = 0.0) -> float:
        values = self.samples.get(name)
        return values[-1] if values else default

    def summary(self) -> dict[str, dict[str, float]]:
        """Per stage: n, mean, p50, p95, max (ms); plus 'total' and 'non_inference'."""
        out = {}
        names = list(STAGES) + [n for n in self.samples if n not in STAGES]
        for name in names:
            values = self.samples.get(name)
            if values:
                out[name] = _stats(values)
        if self.totals:
            out["total"] = _stats(self.totals)
        return out


class _Stage:
    __slots__ = ("timer", "name", "t0")

    def __init__(self, timer: LoopTimer, name: str) -> None:
        self.timer = timer
        self.name = name
        self.t0 = 0.0

    def __enter__(self) -> None:
        timer = self.timer
        self.t0 = timer.clock()
        if timer._start is None:
            timer._start = self.t0

    def __exit__(self, *exc: object) -> None:
        timer = self.timer
        timer.add(self.name, (timer.clock() - self.t0) * 1000.0)


def _stats(values) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {"n": int(arr.size), "mean_ms": float(arr.mean()), "p50_ms": float(np.percentile(arr, 50)),
            "p95_ms": float(np.percentile(arr, 95)), "max_ms": float(arr.max())}
