"""sd_notify and the watchdog, against a real unix datagram socket bound here."""

from __future__ import annotations

import os
import signal
import socket
import tempfile
import time
import uuid

import pytest

from hallnav.shared import systemd


def _bind(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + address[1:] if address.startswith("@") else address)
    sock.settimeout(2.0)
    return sock


@pytest.fixture
def notify_socket(monkeypatch):
    """An abstract-namespace socket as $NOTIFY_SOCKET (what systemd >= 254 may use)."""
    address = f"@hallnav-test-{uuid.uuid4().hex}"
    sock = _bind(address)
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    yield sock
    sock.close()


def _pending(sock: socket.socket) -> list[bytes]:
    sock.setblocking(False)
    out = []
    try:
        while True:
            out.append(sock.recv(4096))
    except BlockingIOError:
        pass
    finally:
        sock.settimeout(2.0)
    return out


def test_ready_status_stopping_reach_the_socket(notify_socket):
    assert systemd.notify_ready("serving r1")
    assert notify_socket.recv(4096) == b"READY=1\nSTATUS=serving r1"
    assert systemd.notify_status("two\nlines")
    # A newline would inject a second assignment into the datagram.
    assert notify_socket.recv(4096) == b"STATUS=two lines"
    assert systemd.notify_extend_timeout(1.5)
    assert notify_socket.recv(4096) == b"EXTEND_TIMEOUT_USEC=1500000"
    assert systemd.notify_stopping()
    assert notify_socket.recv(4096) == b"STOPPING=1"


def test_notify_never_blocks_when_systemd_lags(notify_socket):
    # Nobody reads the socket: its queue fills after a few datagrams. A
    # blocking send would now hang the caller (it did hang the router).
    started = time.monotonic()
    results = [systemd.notify_watchdog() for _ in range(2000)]
    assert time.monotonic() - started < 2.0
    assert results[0] is True and results[-1] is False
    assert len(_pending(notify_socket)) == results.count(True)


def test_path_socket(monkeypatch):
    # A short folder: unix socket paths are limited to 108 bytes.
    with tempfile.TemporaryDirectory(prefix="hn") as folder:
        path = os.path.join(folder, "notify")
        sock = _bind(path)
        try:
            monkeypatch.setenv("NOTIFY_SOCKET", path)
            assert systemd.notify_watchdog()
            assert sock.recv(4096) == b"WATCHDOG=1"
        finally:
            sock.close()


def test_no_systemd_is_a_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert systemd.notify_ready() is False
    assert systemd.Watchdog().kick() is False


def test_unreachable_socket_does_not_raise(monkeypatch, tmp_path):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens"))
    assert systemd.notify_ready() is False


def test_watchdog_interval_from_environment(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "5000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert systemd.watchdog_interval() == pytest.approx(2.5)
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert systemd.watchdog_interval() == pytest.approx(2.5)
    # Inherited from a parent service: not ours to feed.
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    assert systemd.watchdog_interval() is None
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    monkeypatch.setenv("WATCHDOG_USEC", "0")
    assert systemd.watchdog_interval() is None
    monkeypatch.setenv("WATCHDOG_USEC", "soon")
    assert systemd.watchdog_interval() is None


def test_watchdog_sends_at_most_every_half_period(notify_socket, monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")  # kick every 1.0 s
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    now = [100.0]
    watchdog = systemd.Watchdog(clock=lambda: now[0])
    assert watchdog.enabled and watchdog.interval_s == pytest.approx(1.0)

    sent_at = []
    for _ in range(50):  # a 50 Hz loop for one second... and a bit
        if watchdog.kick():
            sent_at.append(now[0])
        now[0] += 0.021
    assert sent_at == pytest.approx([100.0, 100.0 + 0.021 * 48])
    assert _pending(notify_socket) == [b"WATCHDOG=1", b"WATCHDOG=1"]
    assert watchdog.sent == 2


def test_watchdog_disabled_without_watchdog_usec(notify_socket):
    watchdog = systemd.Watchdog()
    assert not watchdog.enabled
    assert not any(watchdog.kick() for _ in range(10))
    assert _pending(notify_socket) == []


def test_sigterm_sets_the_stop_event_then_restores_the_handler():
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        stop = systemd.install_stop_handlers()
        assert not stop.is_set()
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(2.0)
        # The next signal gets the previous behaviour (here: pytest's/Python's).
        assert signal.getsignal(signal.SIGTERM) == before[signal.SIGTERM]
        assert signal.getsignal(signal.SIGINT) == before[signal.SIGINT]
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
