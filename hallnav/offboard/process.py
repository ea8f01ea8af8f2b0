"""The ``hallnav offboard`` process: open the mission service, serve until SIGTERM/SIGINT, close.

Usage:
    from hallnav.offboard.process import run_service
    run_service(load("deploy/config/offboard.yaml"))
"""

from __future__ import annotations

import logging
import os
import threading

from hallnav.offboard.config import OffboardConfig
from hallnav.offboard.service import MissionService
from hallnav.shared import systemd

log = logging.getLogger("hallnav.offboard.service")

OPEN_RETRY_S = 2.0  # Zenoh session could not open: try again after this
CLOSE_TIMEOUT_S = 8.0  # on stop: the most a Zenoh close may take before we exit anyway


def run_service(cfg: OffboardConfig) -> int:
    """Open, serve until SIGTERM/SIGINT, close (the ``hallnav offboard`` command)."""
    stop = systemd.install_stop_handlers()
    service = MissionService(cfg)
    try:
        # The router may be down at boot (or a client config may refuse to open without it):
        # keep trying rather than exit, so that systemd does not have to restart-loop us.
        while True:
            try:
                service.start()
                break
            except RuntimeError as exc:
                log.warning("%s; retrying in %g s", exc, OPEN_RETRY_S)
                if stop.wait(OPEN_RETRY_S):
                    return 0
        service.run(stop)
    finally:
        close_within(service, CLOSE_TIMEOUT_S)
    return 0


def close_within(service: MissionService, timeout: float) -> None:
    """Close the service, but do not let a Zenoh session that will not close hold up a stop
    (systemd would escalate to SIGKILL): after ``timeout`` seconds, log it and exit."""
    closer = threading.Thread(target=service.close, name="close", daemon=True)
    closer.start()
    closer.join(timeout)
    if closer.is_alive():
        log.warning("Zenoh session did not close within %g s; exiting without it (the mission log is "
                    "committed)", timeout)
        logging.shutdown()
        os._exit(0)
