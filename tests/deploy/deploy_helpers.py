"""Helpers for tests/deploy: a real `hallnav router` process, role configs.

A module with its own name (not conftest) so that `from deploy_helpers import ...`
cannot pick up another package's conftest.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from hallnav.shared.localhost import free_port
from hallnav.shared.session import payload_bytes

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "deploy" / "zenoh"
ROLES = ("edge", "offboard", "operator", "dashboard")

# Starts the router the way hallnav-router.service does: with
# MemoryDenyWriteExecute=yes. PR_SET_MDWE (Linux >= 6.3) is the same W^X rule
# enforced by the kernel; where it is missing the router simply runs without.
_LAUNCH = """
import ctypes, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0)  # PR_SET_MDWE, REFUSE_EXEC_GAIN
except Exception:
    pass
from hallnav.cli import main
sys.exit(main(sys.argv[1:]))
"""




@dataclass
class RouterProcess:
    process: subprocess.Popen
    port: int
    notify: socket.socket
    messages: list[bytes] = field(default_factory=list)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def read_notify(self, timeout: float) -> list[bytes]:
        """Collect sd_notify datagrams for up to ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            self.notify.settimeout(left)
            try:
                self.messages.append(self.notify.recv(4096))
            except TimeoutError:
                break
        return self.messages

    def wait_for(self, datagram: bytes, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(m.split(b"\n")[0] == datagram for m in self.messages):
                return True
            if self.process.poll() is not None:
                return False
            self.read_notify(0.1)
        return False


def start_router(*extra: str, watchdog_usec: int = 400_000) -> RouterProcess:
    address = f"@hallnav-router-test-{uuid.uuid4().hex}"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind("\0" + address[1:])
    port = free_port()
    env = dict(os.environ, NOTIFY_SOCKET=address, WATCHDOG_USEC=str(watchdog_usec), RUST_LOG="error")
    env.pop("WATCHDOG_PID", None)
    process = subprocess.Popen(
        [sys.executable, "-c", _LAUNCH, "router", "--config", str(ZENOH_DIR / "router.json5"),
         "--listen", f"tcp/127.0.0.1:{port}", *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    router = RouterProcess(process, port, notify)
    if not router.wait_for(b"READY=1", timeout=15):
        process.kill()
        out, err = process.communicate()
        notify.close()
        raise RuntimeError(f"router did not get ready (exit {process.returncode}): {err.strip()}")
    return router


def stop_router(router: RouterProcess, timeout: float = 10) -> tuple[int, str]:
    if router.process.poll() is None:
        router.process.send_signal(signal.SIGTERM)
    try:
        _out, err = router.process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        router.process.kill()
        _out, err = router.process.communicate()
    router.read_notify(0.2)
    router.notify.close()
    return router.process.returncode, err


def role_config(role: str, endpoint: str, **overrides):
    """The shipped deploy/zenoh/<role>.json5, pointed at ``endpoint``, in its own mode."""
    import zenoh

    from hallnav.shared.session import SessionConfig

    path = ZENOH_DIR / f"{role}.json5"
    mode = json.loads(zenoh.Config.from_file(str(path)).get_json("mode"))
    return SessionConfig(mode=mode, connect=[endpoint], config_file=str(path), **overrides)


SETTLE_S = 0.4  # after a positive control arrived: time for a denied one to have arrived too


def collect(session, key: str):
    """Subscribe ``key``; returns (subscriber, queue of payloads)."""
    received: queue.Queue[bytes] = queue.Queue()
    subscriber = session.declare_subscriber(key, lambda sample: received.put(payload_bytes(sample)))
    return subscriber, received


def drain(received: queue.Queue) -> list[bytes]:
    items = []
    while True:
        try:
            items.append(received.get_nowait())
        except queue.Empty:
            return items


def put_until_received(session, key: str, payload: bytes, received: queue.Queue,
                       timeout: float = 5.0) -> list[bytes]:
    """Put ``payload`` until it shows up in ``received``; returns all that arrived."""
    seen: list[bytes] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        session.put(key, payload)
        time.sleep(0.1)
        seen += drain(received)
        if payload in seen:
            return seen
    raise AssertionError(f"{payload!r} on {key} never arrived (got {seen!r})")
