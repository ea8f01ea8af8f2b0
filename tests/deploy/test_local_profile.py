"""Running by hand on one machine with ``--profile local``, as the README shows.

Router, offboard and edge are started exactly as documented (``hallnav router``,
``hallnav offboard``, ``hallnav edge`` with ``HALLNAV_PROFILE=local``), logins and
access control on, the shipped configs and network; then the operator commands.
Only the port (``HALLNAV_LOCAL_ENDPOINT``, a free one) and ``HOME`` (where the
mission log goes) differ from a user's shell. Every wait is on readiness.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time

import pytest

from hallnav.deploy.procs import ProcessGroup, hallnav_argv

from deploy_helpers import free_port


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def _until(what: str, check, timeout: float, procs: ProcessGroup):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        procs.check_alive()
        result = check()
        if result:
            return result
        time.sleep(0.3)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.mark.timeout(280)
def test_the_local_profile_runs_everything_by_hand(tmp_path):
    port = free_port()
    env = dict(os.environ, HALLNAV_PROFILE="local", HALLNAV_LOCAL_ENDPOINT=f"tcp/127.0.0.1:{port}",
               HOME=str(tmp_path), RUST_LOG="error")

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(hallnav_argv(*args), env=env, capture_output=True, text=True, timeout=60)

    with ProcessGroup(tmp_path / "logs") as procs:
        procs.start("router", hallnav_argv("router"), env=env)
        _until("the router to listen", lambda: _listening(port), 60, procs)
        procs.start("offboard", hallnav_argv("offboard"), env=env)
        edge = procs.start("edge", hallnav_argv("edge", "--quiet"), env=env)

        goto = _until("goto r1 library to be accepted",
                      lambda: (r := run("goto", "r1", "library", "--timeout", "5")).returncode == 0 and r, 180, procs)
        # The library is on hallway 3.
        assert "dispatched" in goto.stdout and goto.stdout.rstrip().endswith("-> 3"), goto.stdout
        status = _until("r1's mission underway in telemetry",
                        lambda: (r := run("status", "r1")).returncode == 0 and "underway" in r.stdout and r, 60, procs)
        assert "r1" in status.stdout
        assert (tmp_path / ".local" / "state" / "hallnav" / "offboard.db").is_file()

        wrong = run("status", "--user", "operator", "--password", "not-the-password")
        assert wrong.returncode != 0
        lines = wrong.stderr.strip().splitlines()
        assert len(lines) == 1 and "refused" in lines[0] and "'operator'" in lines[0], wrong.stderr
        nobody = run("status", "--connect", f"tcp/127.0.0.1:{free_port()}")
        assert nobody.returncode != 0 and "nothing listens at" in nobody.stderr, nobody.stderr
        assert run("stop", "r1").returncode == 0, edge.log_tail()
