"""``hallnav edge``: run the robot's edge process.

Usage:
    hallnav edge --profile local                                        # sim, lockstep, on this machine's router
    hallnav edge --config deploy/config/edge.yaml                       # sim, lockstep
    hallnav edge --config deploy/config/edge.yaml --realtime --max-seconds 60
    hallnav edge --config /etc/hallnav/edge.yaml --robot r2 --connect tcp/10.0.0.5:7447
    hallnav edge --config deploy/config/edge.yaml --record runs/today   # frames + predictions + commands
    hallnav edge --config deploy/config/edge.yaml --record-mcap runs/today.mcap   # the same for Foxglove / ROS 2

``hallnav edge eval-routes`` and ``hallnav bench edge`` drive the simulator
and come from hallnav/sim/cli.py.

Exit codes: 0 ok; 2 a bad config, map or model (one line on stderr naming it).
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

from hallnav.shared import paths, profiles
from hallnav.shared.errors import CommandError


def load_from_args(args, overrides: dict | None = None):
    from hallnav.edge.config import load_edge_config
    from hallnav.shared.config import ConfigError
    from hallnav.shared.mapfile import MapError, load_map

    over: dict = dict(overrides or {})
    if getattr(args, "robot", None):
        over["robot"] = args.robot
    try:
        zenoh_over = profiles.zenoh_overrides("edge", getattr(args, "profile", None), getattr(args, "connect", None),
                                              getattr(args, "zenoh_config", None))
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    if zenoh_over:
        over["zenoh"] = zenoh_over
    if getattr(args, "map", None):
        over["map"] = args.map
    sim_over = {}
    if getattr(args, "realtime", False):
        sim_over["lockstep"] = False
    if getattr(args, "lockstep", False):
        sim_over["lockstep"] = True
    if getattr(args, "seed_sim", None) is not None:
        sim_over["seed"] = args.seed_sim
    if getattr(args, "pedestrians", None) is not None:
        sim_over["pedestrians"] = args.pedestrians
    if sim_over:
        over["sim"] = sim_over
    perception = getattr(args, "perception", None)
    if perception:
        over["perception"] = {"type": perception}
        if getattr(args, "model", None) and perception == "network":
            over["perception"]["model"] = args.model
    elif getattr(args, "model", None):
        over["perception"] = {"model": args.model}
    try:
        cfg = load_edge_config(args.config, over)
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc), 2) from None
    try:
        map_ = load_map(cfg.map)
    except MapError as exc:
        raise CommandError(str(exc), 2) from None
    return cfg, map_


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def cmd_edge(args) -> int:
    setup_logging(not args.quiet)
    cfg, map_ = load_from_args(args)
    from hallnav.edge.node import run_node

    recorder: Any = None
    if args.record and args.record_mcap:
        raise CommandError("--record and --record-mcap: choose one (hallnav dataset import-mcap turns an MCAP "
                           "recording into a dataset)", 2)
    if args.record_mcap:
        from hallnav.edge.mcap_record import McapRecorder
        from hallnav.shared.mcaplog import McapFileError

        try:
            recorder = McapRecorder(args.record_mcap, map_, cfg.geometry.model(), cfg.robot)
        except (McapFileError, ImportError) as exc:
            raise CommandError(f"--record-mcap: {exc}", 2) from None
    if args.record:
        from hallnav.edge.record import Recorder
        from hallnav.shared.dataset import DatasetError

        try:
            recorder = Recorder(args.record, map_, cfg.geometry.model(), cfg.robot)
        except DatasetError as exc:
            raise CommandError(f"--record: {exc}", 2) from None
    lockstep = None
    if args.realtime:
        lockstep = False
    elif args.lockstep:
        lockstep = True
    try:
        return run_node(cfg, map_, lockstep=lockstep, max_seconds=args.max_seconds, recorder=recorder)
    except RuntimeError as exc:  # e.g. cannot open the Zenoh session, a camera that will not open
        raise CommandError(str(exc), 2) from None


def add_config_options(p: argparse.ArgumentParser, config_required: bool = False) -> None:
    p.add_argument("--config", metavar="FILE", required=config_required,
                   default=None if config_required else str(paths.shipped("deploy/config/edge.yaml")),
                   help="edge config YAML (its 'edge:' section); default: the shipped deploy/config/edge.yaml "
                        "(sim camera and body)")
    p.add_argument("--robot", metavar="NAME", help="override the robot name")
    p.add_argument("--map", metavar="FILE", help="override the map file")
    p.add_argument("--model", metavar="FILE", help="override perception.model")


def register(groups) -> None:
    p = groups["root"].add_parser(
        "edge", help="run the robot's edge process (camera, perception, safety, control, drive)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_options(p)
    p.add_argument("--record", metavar="DIR", help="record frames, predictions and commands as a dataset")
    p.add_argument("--record-mcap", metavar="FILE",
                   help="record frames (JPEG), predictions, the virtual scan, pose, commands and events as an MCAP "
                        "file (Foxglove, ROS 2); written as FILE.part, renamed to FILE when the edge stops")
    profiles.add_link_options(p, "edge")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="sim at wall-clock pace (demos)")
    mode.add_argument("--lockstep", action="store_true", help="sim stepped by sim.dt per frame (deterministic)")
    p.add_argument("--max-seconds", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--quiet", action="store_true", help="only warnings on stderr")
    p.set_defaults(func=cmd_edge)
    # hallnav.sim adds ``hallnav edge eval-routes`` here: the closed loop needs the simulator.
    groups["edge"] = p.add_subparsers(dest="edge_action", metavar="ACTION")
