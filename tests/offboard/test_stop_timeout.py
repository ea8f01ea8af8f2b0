"""A stop whose close will not finish still ends the process, with a line saying why."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

HANGING_CLOSE = textwrap.dedent(
    """\
    import logging, threading, time
    from hallnav.offboard.service import _close_within

    logging.basicConfig(level=logging.INFO)

    class Hangs:
        def close(self):
            threading.Event().wait()   # a Zenoh session that never closes

    _close_within(Hangs(), 0.5)
    print("returned")                  # must not be reached: the process exits inside
    """
)

QUICK_CLOSE = textwrap.dedent(
    """\
    from hallnav.offboard.service import _close_within

    class Closes:
        def close(self):
            print("closed")

    _close_within(Closes(), 5.0)
    print("returned")
    """
)


def _run(code: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    return proc, time.monotonic() - t0


def test_a_close_that_hangs_exits_after_the_timeout():
    proc, took = _run(HANGING_CLOSE)
    assert proc.returncode == 0, proc.stderr
    assert "did not close within 0.5 s" in proc.stderr
    assert "returned" not in proc.stdout
    _, base_took = _run("import hallnav.offboard.service")
    assert took - base_took < 10.0   # the 0.5 s wait plus noise, nowhere near a hang


def test_a_close_that_finishes_returns_normally():
    proc, _ = _run(QUICK_CLOSE)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["closed", "returned"]
    assert "did not close" not in proc.stderr
