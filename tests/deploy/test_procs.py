"""A parent takes its children down: on SIGTERM, SIGINT and SIGHUP, and when it dies (PR_SET_PDEATHSIG).

`hallnav demo` killed by `timeout`, systemd or CI must not leave its router,
offboard and edge running; every wait here is on a readiness line or a pid.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hallnav.deploy.procs import hallnav_argv

# As a foreground command in a terminal: SIGINT raises KeyboardInterrupt. (A shell's background job, e.g. a
# test run under nohup or '&', starts with SIGINT ignored, and Python keeps it ignored.)
PARENT = r"""
import signal, sys, time
from pathlib import Path
from hallnav.deploy.procs import ProcessGroup
signal.signal(signal.SIGINT, signal.default_int_handler)
with ProcessGroup(Path(sys.argv[1])) as group:
    for name in ("a", "b"):
        group.start(name, [sys.executable, "-c", "import time; time.sleep(600)"])
    print(" ".join(str(c.popen.pid) for c in group.children), flush=True)
    time.sleep(600)
"""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _gone(pids: list[int], timeout: float) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGKILL],
                         ids=lambda s: signal.Signals(s).name)
def test_the_children_go_when_the_parent_is_signalled_or_killed(tmp_path, sig):
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.send_signal(sig)
        code = parent.wait(timeout=30)
        assert _gone(pids, 15) == [], f"children left after {signal.Signals(sig).name}"
        if sig != signal.SIGKILL:
            assert code in (128 + sig, -sig, 130), code
    finally:
        parent.kill()
        parent.wait()


@pytest.mark.timeout(240)
def test_the_demo_killed_with_sigterm_leaves_nothing_running(tmp_path):
    demo = subprocess.Popen(hallnav_argv("demo", "--oracle", "--pedestrians", "0", "--furniture", "0",
                                         "--logs", str(tmp_path / "logs")),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        for line in demo.stdout:
            lines.append(line)
            if "all up" in line:
                break
        assert any("all up" in line for line in lines), "".join(lines)
        services = _children(demo.pid)
        assert len(services) >= 3, services                      # router, offboard, edge-r1
        demo.send_signal(signal.SIGTERM)
        demo.wait(timeout=60)
        assert _gone(services, 20) == [], "services left running after the demo got SIGTERM"
    finally:
        demo.kill()
        demo.wait()
