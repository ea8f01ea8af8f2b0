"""One progress bar for every long command (dataset generation, caching, training, evaluation).

On a terminal it redraws one stderr line in place, at most 4 times a second;
anywhere else (a log file, the journal, CI) it prints a plain line at most
every ``log_every_s`` seconds and at the end, with no carriage returns or
escape codes. The estimate counts only work timed by this bar, so a resumed
run's ETA is not fooled by the steps done before it.
"""

from __future__ import annotations

import math
import sys
import time


class Progress:
    def __init__(self, total: int, label: str, stream=None, done: int = 0, unit: str = "",
                 log_every_s: float = 10.0):
        """``done``: work finished before this bar started (a resumed run), shown but not timed;
        ``unit``: shown with the rate ("frames" gives "31.2 frames/s"); empty shows no rate."""
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.done = self._first = int(done)
        self.unit = unit
        self.t0 = time.monotonic()
        self._last = -math.inf
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._interval = 0.25 if self._tty else log_every_s
        self._printed_at = -1
        self.note = ""

    def update(self, n: int = 1, note: str | None = None) -> None:
        self.done += n
        if note is not None:
            self.note = note
        now = time.monotonic()
        if now - self._last >= self._interval or self.done >= self.total:
            self._last = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The bar as one line of text."""
        now = time.monotonic() if now is None else now
        frac = min(self.done / self.total, 1.0)
        elapsed = now - self.t0
        timed = self.done - self._first
        eta = elapsed * (self.total - self.done) / timed if timed > 0 else 0.0
        rate = f" {timed / elapsed:5.1f} {self.unit}/s," if self.unit and elapsed > 0 else ""
        bar = "#" * int(frac * 24)
        text = f"{self.label} [{bar:<24}] {self.done}/{self.total}{rate} {elapsed:5.0f}s eta {eta:5.0f}s"
        return f"{text} {self.note}".rstrip()

    def _draw(self, now: float) -> None:
        if self._tty:
            self.stream.write(f"\r{self.line(now)}\033[K")
        else:
            self.stream.write(self.line(now) + "\n")
        self._printed_at = self.done
        self.stream.flush()

    def close(self) -> None:
        if self._tty:
            self._draw(time.monotonic())
            self.stream.write("\n")
        elif self._printed_at != self.done:   # the last update printed the final line already otherwise
            self._draw(time.monotonic())
        self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
