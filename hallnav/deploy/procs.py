"""Start and stop a set of hallnav service processes (the demo, end-to-end tests).

Every child gets its own process group and a log file; ``stop_all`` sends
SIGTERM (the services stop the robot and close their Zenoh sessions on it),
waits, then SIGKILLs whatever is left, so nothing outlives the caller. Used as
a context manager, the group also stops its children when the caller gets
SIGINT (Ctrl-C), SIGTERM (``timeout``, systemd, CI) or SIGHUP (a closed
terminal): those signals end the ``with`` block, whose exit stops them. And
each child asks the kernel for SIGTERM should its parent die without a word
(SIGKILL, a crash): PR_SET_PDEATHSIG.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path


def hallnav_argv(*args: str) -> list[str]:
    """argv running the hallnav CLI of this very interpreter (no PATH lookup)."""
    return [sys.executable, "-m", "hallnav.cli", *args]


@dataclass
class Child:
    name: str
    popen: subprocess.Popen
    log_path: Path

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class ProcessGroup:
    log_dir: Path
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> Child:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "wb")
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env=full_env, start_new_session=True, preexec_fn=_die_with_parent)
        log.close()
        child = Child(name, popen, log_path)
        self.children.append(child)
        return child

    def check_alive(self) -> None:
        """Raise RuntimeError naming a child that exited, with the end of its log."""
        for child in self.children:
            if not child.alive():
                raise RuntimeError(f"{child.name} exited with status {child.popen.returncode}; "
                                   f"its log ({child.log_path}) ends:\n{child.log_tail()}")

    def stop_all(self, grace_s: float = 8.0) -> dict[str, int]:
        """SIGTERM every child (last started first), then SIGKILL stragglers; exit codes by name."""
        for child in reversed(self.children):
            if child.alive():
                _signal_group(child.popen, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in reversed(self.children):
            try:
                child.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(child.popen, signal.SIGKILL)
                child.popen.wait(timeout=5)
            # The group may hold grandchildren (a bench's publishers): end them too.
            _signal_group(child.popen, signal.SIGKILL)
        return {c.name: c.popen.returncode for c in self.children}

    def __enter__(self) -> ProcessGroup:
        self._handlers: dict[int, object] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGHUP):
                self._handlers[sig] = signal.signal(sig, _exit_on_signal)
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.stop_all()
        finally:
            for sig, handler in self._handlers.items():
                signal.signal(sig, handler)


def _exit_on_signal(signum: int, _frame) -> None:
    """SIGTERM/SIGHUP in the parent: leave the ``with`` block (its exit stops the children), then exit."""
    raise SystemExit(128 + signum)


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (Linux; elsewhere nothing)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def wait_listening(port: int, group: ProcessGroup, timeout: float = 60.0, host: str = "127.0.0.1") -> None:
    """Wait until ``host:port`` accepts TCP connections (a router is up), checking the group's children."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        group.check_alive()
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"nothing listens on {host}:{port} after {timeout:.0f} s")


def _signal_group(popen: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(popen.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
