"""The web dashboard: the fleet on the map, live in a browser, with operator actions after a login.

Usage::

    hallnav dashboard --profile local                 # http://127.0.0.1:8080, router on this machine
    hallnav dashboard --connect tcp/10.0.0.5:7447 --host 0.0.0.0 --port 8080
    hallnav dashboard --zenoh-config /etc/hallnav/zenoh/dashboard.json5 --host 0.0.0.0

The server logs in to the router as the read-only ``dashboard`` role, keeps the
latest value of every telemetry key (``hallnav/*/telemetry/{pose,mission,
safety,health}``, ``hallnav/fleet/telemetry``) and the map (``hallnav/map``),
and streams them to each browser over a WebSocket (``/ws``): a snapshot, then
batched deltas ten times a second, coalesced per key, so a slow browser gets
the latest values and never a backlog. The page (hallnav/dashboard/static/,
plain JS/CSS, nothing fetched from elsewhere) draws the map, each robot with
its heading and route, mission, safety, link and health, recent events, and a
robot's prediction (driveable boundary and goal point on an empty frame).

Operator actions (goto by clicking a place or hallway, pause, resume, cancel,
stop, e-stop, reset, close/open a hallway) need a login: the page sends the
user and password to this server, which opens a second Zenoh session with them;
the router's access control accepts or refuses it. Without one, action requests
get HTTP 403. HTTP API: ``GET /api/state``, ``GET /api/whoami``, ``POST
/api/login {user, password}``, ``POST /api/logout``, ``POST /api/action``
(see hallnav/dashboard/actions.py), ``GET /healthz``.

Stops on SIGTERM/SIGINT; under systemd it says READY=1 once serving and kicks
the watchdog from its event loop.
"""

from __future__ import annotations

import argparse
from pathlib import Path

STATIC = Path(__file__).resolve().parent / "static"
DEFAULT_PORT = 8080
WS_MAX_FRAME = 4096          # bytes of a frame a browser may send (it sends only pings)
WS_MAX_SIZE = 64 * 1024      # uvicorn closes the socket (1009) above this
TICK_S = 0.1                 # deltas to each browser at 10 Hz
SEND_TIMEOUT_S = 5.0         # a browser that takes longer to take one frame is dropped
MAX_OPERATORS = 16
COOKIE = "hallnav_operator"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hallnav.shared import profiles
    profiles.add_link_options(p, "dashboard")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="seconds an action waits for the mission service or the robot (default 5)")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))


def session_config(args: argparse.Namespace):
    """The dashboard role's session: the profile's or the given login, else the shipped dashboard.json5."""
    from hallnav.shared import paths, profiles
    from hallnav.shared.errors import CommandError
    from hallnav.shared.session import SessionConfig
    try:
        over = profiles.zenoh_overrides("dashboard", args.profile, args.connect, args.zenoh_config)
        return SessionConfig(mode=over.get("mode", "client"), connect=over.get("connect", []),
                             config_file=over.get("config_file") or str(paths.shipped("deploy/zenoh/dashboard.json5")))
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None


def run(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from hallnav.dashboard.adapter import TelemetryLink
    from hallnav.dashboard.app import Dashboard, build_app
    from hallnav.dashboard.hub import Hub
    from hallnav.shared import systemd
    from hallnav.shared.errors import CommandError

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not 0 < args.port < 65536:
        raise CommandError(f"--port must be 1..65535, got {args.port}", 2)
    if args.timeout <= 0:
        raise CommandError(f"--timeout must be > 0 s, got {args.timeout}", 2)
    cfg = session_config(args)
    hub = Hub()
    link = TelemetryLink(cfg, hub)
    try:
        link.open()
    except RuntimeError as exc:
        raise CommandError(str(exc), 8) from None
    dash = Dashboard(hub, cfg, action_timeout=args.timeout, tick_s=TICK_S)
    server = uvicorn.Server(uvicorn.Config(build_app(dash), host=args.host, port=args.port, log_level="warning",
                                           access_log=False, ws_max_size=WS_MAX_SIZE, lifespan="on"))
    dash.started = lambda: bool(server.started)
    logging.getLogger(__name__).info("serving http://%s:%d/ (telemetry from %s)", args.host, args.port,
                                     ", ".join(cfg.connect) or cfg.config_file)
    # uvicorn handles SIGTERM/SIGINT while it serves, then re-raises the signal to the handlers it found:
    # let those be ours, so that the sessions below are closed and the exit is 0, as systemd expects.
    systemd.install_stop_handlers()
    try:
        server.run()
    finally:
        systemd.notify_stopping()
        dash.close()
        link.close()
    return 0 if server.started else 1
