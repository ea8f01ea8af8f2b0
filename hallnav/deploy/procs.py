"""Start and stop a set of hallnav service processes (the demo, end-to-end tests).

Every child gets its own process group and a log file; ``stop_all`` sends
SIGTERM (the services stop the robot and close their Zenoh sessions on it),
waits, then SIGKILLs whatever is left, so nothing outlives the caller — also
on Ctrl-C, since callers use ``ProcessGroup`` as a context manager.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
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
                                 env=full_env, start_new_session=True)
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

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


def _signal_group(popen: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(popen.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
