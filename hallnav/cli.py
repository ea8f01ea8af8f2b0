"""The one `hallnav` command; each package contributes its subcommands.

Usage:
    hallnav --help                       every command, one line each
    hallnav map check deploy/maps/default.yaml
    hallnav route deploy/maps/default.yaml 1 library
    hallnav demo

Each package has a ``cli.py`` with ``register(groups)``: ``groups`` maps
"root", "bench", "dataset" and "map" to argparse sub-parser collections, so two
packages can add commands to one group (``hallnav dataset generate`` comes from
sim/, ``hallnav dataset select`` from training/). ``register`` must stay cheap:
heavy imports (torch, zenoh, cv2) happen inside the command handlers, so that
``hallnav --help`` is instant.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import signal
import sys

from hallnav.shared.errors import CommandError

# Packages whose cli.register() adds commands, in --help order.
_PACKAGES = (
    "hallnav.deploy.cli",
    "hallnav.offboard.cli",
    "hallnav.dashboard.cli",
    "hallnav.edge.cli",
    "hallnav.sim.cli",
    "hallnav.training.cli",
    "hallnav.shared.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hallnav",
        description="Camera-only navigation for wheeled robots in and around buildings.",
        epilog="Run 'hallnav COMMAND --help' for the manual of one command.",
    )
    root = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = root.add_parser("bench", help="benchmarks (offboard, sim, inference, edge)",
                            description="Benchmarks; each prints its figures and the machine it ran on.")
    dataset = root.add_parser("dataset", help="datasets: generate, check, show, import, select",
                              description="Labelled datasets in hallnav's format (see README).")
    map_ = root.add_parser("map", help="map files: check, render, generate",
                           description="Topological map files (YAML, see README).")
    groups = {
        "root": root,
        "bench": bench.add_subparsers(dest="bench", metavar="WHAT", required=True),
        "dataset": dataset.add_subparsers(dest="dataset", metavar="ACTION", required=True),
        "map": map_.add_subparsers(dest="map_action", metavar="ACTION", required=True),
    }
    for name in _PACKAGES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(groups)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    # `kill -USR1 PID` prints every thread's stack to stderr (the journal, for a
    # service): the one way to see where a process that will not stop is stuck.
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (AttributeError, ValueError, OSError):  # stderr without a file descriptor (called in-process)
        pass
    try:
        result = func(args)
    except CommandError as exc:
        print(f"hallnav {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"hallnav {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
