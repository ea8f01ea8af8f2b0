"""A robot's own login may act only as that robot (``hallnav router add-robot``), against a real router.

With the shared ``edge`` login one robot's credentials could publish as any
robot and create new ones; an ``edge-r7`` login is bound to ``hallnav/r7/...``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time

import pytest

from hallnav.deploy.procs import hallnav_argv
from hallnav.shared import keys
from hallnav.shared.session import SessionConfig, open_session

from deploy_helpers import (
    SETTLE_S,
    ZENOH_DIR,
    collect,
    drain,
    put_until_received,
    role_config,
    start_router,
    stop_router,
)


@pytest.fixture
def zenoh_dir(tmp_path):
    for name in ("router.json5", "credentials.txt"):
        shutil.copy(ZENOH_DIR / name, tmp_path / name)
    return tmp_path


def test_a_robot_login_publishes_as_its_robot_only(zenoh_dir):
    made = subprocess.run(hallnav_argv("router", "add-robot", "r7", "--config", str(zenoh_dir / "router.json5")),
                          capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    session_file = zenoh_dir / "edge-r7.json5"
    assert (session_file.stat().st_mode & 0o777) == 0o600
    again = subprocess.run(hallnav_argv("router", "add-robot", "r7", "--config", str(zenoh_dir / "router.json5")),
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "has a login already" in again.stderr

    router = start_router("--config", str(zenoh_dir / "router.json5"))
    try:
        robot = open_session(SessionConfig(mode="client", connect=[router.endpoint], config_file=str(session_file)))
        watcher = open_session(role_config("offboard", router.endpoint))
        try:
            own, got_own = collect(watcher, keys.status("r7"))
            other, got_other = collect(watcher, keys.status("r8"))
            status = json.dumps({"who": "r7"}).encode()
            put_until_received(robot, keys.status("r7"), status, got_own)      # its own key: through
            robot.put(keys.status("r8"), b"as r8")                             # another robot's: dropped
            robot.put("hallnav/fake1/edge/event", b"a new robot")
            time.sleep(SETTLE_S)
            assert drain(got_other) == []
            token = robot.liveliness().declare_token(keys.edge_alive("r8"))    # nor alive as r8
            time.sleep(SETTLE_S)
            alive = [str(r.ok.key_expr) for r in watcher.liveliness().get("hallnav/*/edge/alive", timeout=1.0)
                     if r.ok is not None]
            assert keys.edge_alive("r8") not in alive
            token.undeclare()
            own.undeclare()
            other.undeclare()
        finally:
            robot.close()
            watcher.close()
    finally:
        code, err = stop_router(router)
    assert code == 0, err
