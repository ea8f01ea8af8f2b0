"""Fixtures for tests/dashboard: the dashboard app served in this process, and the deployment's helpers.

The browser test runs the real processes (router, offboard, a sim edge, the
dashboard) with tests/deploy's helpers: that folder is put on sys.path here, as
pytest does for its own tests, so `from deploy_helpers import ...` finds it.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import pytest

DEPLOY_TESTS = Path(__file__).resolve().parents[1] / "deploy"
if str(DEPLOY_TESTS) not in sys.path:
    sys.path.insert(0, str(DEPLOY_TESTS))

pytest.importorskip("starlette", reason="the dashboard needs the 'web' extra (starlette, uvicorn)")
pytest.importorskip("uvicorn", reason="the dashboard needs the 'web' extra (starlette, uvicorn)")


class Served:
    """A ``Dashboard`` app on uvicorn in a thread: its URL, its hub, and a way to stop it."""

    def __init__(self, dash, port: int):
        import uvicorn

        from hallnav.dashboard.app import build_app
        from hallnav.dashboard.server import WS_MAX_SIZE

        self.dash, self.hub, self.port = dash, dash.hub, port
        self.url = f"http://127.0.0.1:{port}"
        self.server = uvicorn.Server(uvicorn.Config(build_app(dash), host="127.0.0.1", port=port, log_level="warning",
                                                    ws_max_size=WS_MAX_SIZE, lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def start(self) -> Served:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            assert time.monotonic() < deadline and self.thread.is_alive(), "the dashboard app did not start"
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)




@pytest.fixture
def served(router):
    """The dashboard app with an empty hub, logged in to ``router`` as the dashboard role."""
    from hallnav.dashboard.app import Dashboard
    from hallnav.dashboard.hub import Hub

    from deploy_helpers import free_port, role_config

    app = Served(Dashboard(Hub(), role_config("dashboard", router.endpoint), action_timeout=1.0, tick_s=0.05),
                 free_port()).start()
    try:
        yield app
    finally:
        app.stop()
