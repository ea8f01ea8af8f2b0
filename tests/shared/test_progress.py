"""The progress bar's estimate counts only the work timed by this bar (a resumed run)."""

from __future__ import annotations

import io
import re
import time

from hallnav.shared.progress import Progress


def _eta(text: str) -> float:
    return float(re.findall(r"eta\s+(\d+)s", text)[-1])


def test_eta_of_a_resumed_run_uses_only_the_steps_timed_here():
    out = io.StringIO()
    bar = Progress(1000, "phase 2", stream=out, done=900)     # resumed at step 900 of 1,000
    bar.t0 = time.monotonic() - 20                              # 20 s for the next 10 steps
    bar.update(10)
    assert "910/1000" in out.getvalue()
    assert abs(_eta(out.getvalue()) - 20 * 90 / 10) <= 2         # 90 steps left at 2 s each, not 0.2 s
    fresh = io.StringIO()
    bar = Progress(100, "phase 2", stream=fresh)
    bar.t0 = time.monotonic() - 10
    bar.update(25)
    assert abs(_eta(fresh.getvalue()) - 30) <= 2
