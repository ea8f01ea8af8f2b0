"""Stopping the mission service: a signal always ends the loop; a close that will not
finish still ends the process, with a line saying why."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

HANGING_CLOSE = textwrap.dedent(
    """\
    import logging, threading, time
    from hallnav.offboard.process import close_within

    logging.basicConfig(level=logging.INFO)

    class Hangs:
        def close(self):
            threading.Event().wait()   # a Zenoh session that never closes

    close_within(Hangs(), 0.5)
    print("returned")                  # must not be reached: the process exits inside
    """
)

QUICK_CLOSE = textwrap.dedent(
    """\
    from hallnav.offboard.process import close_within

    class Closes:
        def close(self):
            print("closed")

    close_within(Closes(), 5.0)
    print("returned")
    """
)


# The service's own loop on the main thread, idle (no robot), while other signals keep
# landing in its queue wait; then SIGTERM, as systemd sends it.
PESTERED_LOOP = textwrap.dedent(
    """\
    import os, signal, sys, threading, time
    from hallnav.shared.systemd import install_stop_handlers
    from hallnav.offboard.config import OffboardConfig
    from hallnav.offboard.service import MissionService
    from hallnav.shared.session import SessionConfig

    port, map_path, db = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    service = MissionService(OffboardConfig(map=map_path, db=db, zenoh=SessionConfig.loopback(port, listen=True)))
    service.start()
    stop = install_stop_handlers()
    signal.signal(signal.SIGUSR2, lambda *_: None)   # any other signal: a reload, a profiler's timer

    def pester():
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            os.kill(os.getpid(), signal.SIGUSR2)
            time.sleep(0.0003)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=pester, daemon=True).start()
    t0 = time.monotonic()
    service.run(stop)
    print(f"stopped {time.monotonic() - t0:.1f}", flush=True)
    service.close()
    """
)


def _run(code: str, *args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=60)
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


def test_the_loop_ends_on_sigterm_while_other_signals_keep_interrupting_its_wait(port, default_map_path, tmp_path):
    # With queue.SimpleQueue the loop hung in get(timeout=0.02) within the storm (CPython 3.11.7), and the
    # process ran until the 60 s limit; it is the hang that made a SIGTERM'd offboard outlive systemd's wait.
    proc, _ = _run(PESTERED_LOOP, str(port), str(default_map_path), str(tmp_path / "offboard.db"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    took = float(proc.stdout.split("stopped", 1)[1])
    assert 1.4 < took < 10.0   # the 1.5 s storm, then the stop: nowhere near a hang
