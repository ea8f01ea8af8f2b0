"""Commands of the dashboard package: the web dashboard and the Foxglove live view.

Usage::

    hallnav dashboard --connect tcp/127.0.0.1:7447 --port 8080
    hallnav foxglove --connect tcp/127.0.0.1:7447 --port 8765
    hallnav bench dashboard --robots 50 --browsers 5

Each command's module keeps its heavy imports (zenoh, starlette, foxglove) inside
its ``run``, so that ``hallnav --help`` stays fast.
"""

from __future__ import annotations

import argparse


def register(groups: dict) -> None:
    import importlib

    try:
        server = importlib.import_module("hallnav.dashboard.server")
        dashboard_bench = importlib.import_module("hallnav.dashboard.bench")
        foxglove = importlib.import_module("hallnav.dashboard.foxglove")
    except ModuleNotFoundError as exc:   # while the package is being written: no dashboard commands yet
        if not (exc.name or "").startswith("hallnav.dashboard."):
            raise
        return
    root, bench = groups["root"], groups["bench"]
    p = root.add_parser("dashboard", help="web dashboard: the fleet on the map, live, with operator actions",
                        description=server.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    server.add_arguments(p)
    p.set_defaults(func=server.run)

    p = root.add_parser("foxglove", help="Foxglove live view of the fleet (Foxglove WebSocket protocol)",
                        description=foxglove.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    foxglove.add_arguments(p)
    p.set_defaults(func=foxglove.run)

    p = bench.add_parser("dashboard", help="dashboard server CPU and telemetry-to-browser latency",
                         description=dashboard_bench.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    dashboard_bench.add_arguments(p)
    p.set_defaults(func=dashboard_bench.run)
