"""A tiny stderr progress bar (no dependency), redrawn at most 4 times a second."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str, stream=None, done: int = 0):
        """``done``: work finished before this bar started (a resumed run), shown but not timed."""
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.done = self._first = int(done)
        self.t0 = time.monotonic()
        self._last = 0.0
        self.note = ""

    def update(self, n: int = 1, note: str | None = None) -> None:
        self.done += n
        if note is not None:
            self.note = note
        now = time.monotonic()
        if now - self._last >= 0.25 or self.done >= self.total:
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        frac = min(self.done / self.total, 1.0)
        elapsed = now - self.t0
        timed = self.done - self._first
        eta = elapsed * (self.total - self.done) / timed if timed > 0 else 0.0
        bar = "#" * int(frac * 24)
        self.stream.write(f"\r{self.label} [{bar:<24}] {self.done}/{self.total} "
                          f"{elapsed:5.0f}s eta {eta:5.0f}s {self.note}\033[K")
        self.stream.flush()

    def close(self) -> None:
        self._draw(time.monotonic())
        self.stream.write("\n")
        self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
