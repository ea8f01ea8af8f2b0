"""Talking to systemd from a hallnav service: readiness, watchdog, clean stop.

The units in deploy/systemd/ are ``Type=notify`` with a ``WatchdogSec``: systemd
considers a service started only when it says ``READY=1``, and restarts it when
it stops saying ``WATCHDOG=1`` in time -- a hung edge loop is restarted instead
of sitting there with the drive in whatever state it was. This module is the
whole client side of that protocol (sd_notify(3)), in the standard library
only, so that a robot image needs no libsystemd binding.

Every function is a no-op returning False when the process is not under
systemd (no ``$NOTIFY_SOCKET``), so the same service code runs from a shell,
from tests and from a unit. A main loop looks like::

    stop = install_stop_handlers()
    watchdog = Watchdog()
    session = open_session(...)
    try:
        notify_ready()
        while not stop.is_set():
            step()
            watchdog.kick()
    finally:
        notify_stopping()
        session.close()
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

# Only the first failure to reach the socket is logged: a service calls
# notify many times a second and one broken socket must not flood the journal.
_warned = False


def notify(state: str) -> bool:
    """Send one sd_notify datagram (e.g. ``"READY=1"``); True if it was sent.

    Path sockets (``/run/systemd/notify``) and abstract ones (``@name``) are
    supported; other addresses (vsock) are ignored. Errors are logged once and
    swallowed: a service must not die because its supervisor's socket is gone.
    """
    global _warned
    address = os.environ.get("NOTIFY_SOCKET", "")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]
    elif not address.startswith("/"):
        if not _warned:
            log.warning("NOTIFY_SOCKET=%r is not a unix socket address; not notifying systemd", address)
            _warned = True
        return False
    try:
        # Non-blocking: a datagram socket whose reader lags blocks the sender
        # once its queue is full, and the edge loop must never wait on systemd.
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK) as sock:
            sock.sendto(state.encode("utf-8"), address)
    except OSError as exc:
        if not _warned:
            log.warning("cannot notify systemd at %r: %s", os.environ.get("NOTIFY_SOCKET"), exc)
            _warned = True
        return False
    return True


def notify_ready(status: str | None = None) -> bool:
    """Tell systemd start-up is done (after the Zenoh session is open and serving)."""
    state = "READY=1"
    if status:
        state += "\nSTATUS=" + _one_line(status)
    return notify(state)


def notify_stopping() -> bool:
    """Tell systemd the service is shutting down on purpose (not a crash)."""
    return notify("STOPPING=1")


def notify_watchdog() -> bool:
    """Send one watchdog keep-alive; prefer ``Watchdog.kick()`` in loops."""
    return notify("WATCHDOG=1")


def notify_status(text: str) -> bool:
    """Set the one-line status ``systemctl status`` shows (e.g. "following hallway 7")."""
    return notify("STATUS=" + _one_line(text))


def notify_extend_timeout(seconds: float) -> bool:
    """Ask for more start/stop time, e.g. while a TensorRT engine is being built."""
    return notify(f"EXTEND_TIMEOUT_USEC={max(0, int(seconds * 1e6))}")


def _one_line(text: str) -> str:
    # A newline would start a new NAME=value assignment in the datagram.
    return " ".join(text.split())


def watchdog_interval() -> float | None:
    """Seconds between keep-alives systemd asks of this process, or None.

    Half of ``$WATCHDOG_USEC``, as sd_watchdog_enabled(3) recommends. None when
    no watchdog is configured or ``$WATCHDOG_PID`` names another process (the
    variables were inherited from a parent service).
    """
    usec = os.environ.get("WATCHDOG_USEC", "")
    pid = os.environ.get("WATCHDOG_PID", "")
    try:
        usec_value = int(usec)
    except ValueError:
        return None
    if usec_value <= 0:
        return None
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            return None
    return usec_value / 2e6


class Watchdog:
    """Rate-limited ``WATCHDOG=1``: call ``kick()`` once per loop iteration.

    Kicking from the main loop (not from a timer thread) is the point: a timer
    thread keeps kicking while the loop is stuck in a blocking call, so systemd
    would never see the hang. ``kick()`` sends at most once per half watchdog
    period and costs one clock read otherwise.
    """

    def __init__(self, interval_s: float | None = None, clock: Callable[[], float] = time.monotonic):
        """``interval_s`` defaults to ``watchdog_interval()`` (from the environment)."""
        self.interval_s = watchdog_interval() if interval_s is None else interval_s
        self._clock = clock
        self._last: float | None = None
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return self.interval_s is not None

    def kick(self) -> bool:
        """Send a keep-alive if one is due; True if one was sent."""
        if self.interval_s is None:
            return False
        now = self._clock()
        if self._last is not None and now - self._last < self.interval_s:
            return False
        self._last = now
        if notify_watchdog():
            self.sent += 1
            return True
        return False


def install_stop_handlers(
    stop: threading.Event | None = None,
    signals: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGINT),
) -> threading.Event:
    """Make SIGTERM/SIGINT set ``stop`` so the main loop ends and ``finally`` runs.

    systemd stops a unit with SIGTERM (``KillSignal=SIGTERM``); Python's default
    would kill the process before Zenoh sessions are closed and before the edge
    has commanded zero velocity. The first signal only sets the event; the
    handler then restores the previous one, so a second Ctrl-C still
    interrupts a shutdown that hangs. Call from the main thread.
    """
    stop = stop if stop is not None else threading.Event()
    previous = {sig: signal.getsignal(sig) for sig in signals}

    def handler(signum: int, frame: object) -> None:
        log.info("received %s, stopping", signal.Signals(signum).name)
        stop.set()
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)

    for sig in signals:
        signal.signal(sig, handler)
    return stop
