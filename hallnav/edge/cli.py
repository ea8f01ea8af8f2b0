"""``hallnav edge``: run the robot's edge process; ``hallnav edge eval-routes``; ``hallnav bench edge``.

Usage:
    hallnav edge --config deploy/config/edge.yaml                       # sim, lockstep
    hallnav edge --config deploy/config/edge.yaml --realtime --max-seconds 60
    hallnav edge --config /etc/hallnav/edge.yaml --robot r2 --connect tcp/10.0.0.5:7447
    hallnav edge --config deploy/config/edge.yaml --record runs/today   # frames + predictions + commands
    hallnav edge eval-routes --n 20 --seed 1                            # closed loop, shipped network
    hallnav edge eval-routes --n 3 --perception sim_oracle              # control/safety only (dev tool)
    hallnav bench edge                                                   # per-stage timing, Zenoh latency

Exit codes: 0 ok; 1 a failed evaluation; 2 a bad config, map or model (one
line on stderr naming it).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from hallnav.shared.errors import CommandError


def _load(args, overrides: dict | None = None):
    from hallnav.edge.config import load_edge_config
    from hallnav.shared.config import ConfigError
    from hallnav.shared.mapfile import MapError, load_map

    over: dict = dict(overrides or {})
    if getattr(args, "robot", None):
        over["robot"] = args.robot
    if getattr(args, "connect", None):
        over["zenoh"] = {"connect": list(args.connect)}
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


def _logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def cmd_edge(args) -> int:
    _logging(not args.quiet)
    cfg, map_ = _load(args)
    from hallnav.edge.node import run_node

    recorder = None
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


def _route_numbers(text: str) -> list[int]:
    try:
        return [int(k) for k in text.split(",") if k.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected route numbers separated by commas, e.g. 3,13") from None


def cmd_eval_routes(args) -> int:
    _logging(args.verbose)
    cfg, map_ = _load(args)
    from hallnav.edge.evaluate import check_route_numbers, eval_routes, summary_json

    if args.threads:
        cfg.perception.threads = args.threads
    try:
        check_route_numbers(args.only or [], args.n)
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    summary = eval_routes(cfg, map_, n=args.n, seed=args.seed, max_steps=args.max_steps, min_steps=args.min_steps,
                          pedestrians=args.pedestrians, verbose=args.verbose, workers=args.workers,
                          only=args.only)
    for r in summary.results:
        mark = "PASS" if r.passed else "FAIL"
        extra = "" if r.passed else f"  [{r.failure or ''}{'; ' + r.collisions[0] if r.collisions else ''}" \
                                    f"{'; ended in ' + str(r.final_hallway) if not r.correct_hallway else ''}]"
        err = "" if r.stop_error_m is None else f", stop error {r.stop_error_m:+.2f} m"
        replans = f", replanned {r.replans}x" if r.replans else ""
        print(f"{mark} {r.spec}: {r.sim_seconds:.0f} s sim{err}{replans}, intrusions "
              f"{sum(x.handled for x in r.intrusions)}/{len(r.intrusions)} handled{extra}")
    print(summary.line())
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, summary_json(summary))
    need = summary.routes - args.allow_failures
    ok = summary.arrived_right_hallway >= need and summary.collisions == 0 and \
        summary.intrusions_handled == summary.intrusions
    return 0 if ok else 1


def cmd_bench(args) -> int:
    _logging(False)
    from hallnav.edge.bench import run_bench

    cfg, map_ = _load(args)
    if args.threads:
        cfg.perception.threads = args.threads
    report = run_bench(cfg, map_, frames=args.frames, convert=args.convert)
    print(report.text())
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, json.dumps(report.data, indent=2))
    return 0


def _common(p: argparse.ArgumentParser, config_required: bool = False) -> None:
    p.add_argument("--config", metavar="FILE", required=config_required,
                   default=None if config_required else "deploy/config/edge.yaml",
                   help="edge config YAML (its 'edge:' section); default deploy/config/edge.yaml")
    p.add_argument("--robot", metavar="NAME", help="override the robot name")
    p.add_argument("--map", metavar="FILE", help="override the map file")
    p.add_argument("--model", metavar="FILE", help="override perception.model")


def register(groups) -> None:
    p = groups["root"].add_parser(
        "edge", help="run the robot's edge process (camera, perception, safety, control, drive)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.add_argument("--record", metavar="DIR", help="record frames, predictions and commands as a dataset")
    p.add_argument("--connect", metavar="EP", action="append", help="Zenoh endpoint to connect to (repeatable)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="sim at wall-clock pace (demos)")
    mode.add_argument("--lockstep", action="store_true", help="sim stepped by sim.dt per frame (deterministic)")
    p.add_argument("--max-seconds", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--quiet", action="store_true", help="only warnings on stderr")
    p.set_defaults(func=cmd_edge)
    sub = p.add_subparsers(dest="edge_action", metavar="ACTION")
    e = sub.add_parser(
        "eval-routes", help="closed-loop evaluation over random routes in the sim",
        description="Drive N random routes of the map closed-loop in the simulator (lockstep, in-process), "
                    "with pedestrians and one standing in the path per route; print per-route results and "
                    "a summary. Exit 1 unless at least N - allow-failures routes arrive in the right hallway, "
                    "with no collision and every path intrusion handled.")
    _common(e)
    e.add_argument("--n", type=int, default=20, help="number of routes (default 20)")
    e.add_argument("--seed", type=int, default=1, help="route sampling seed (default 1)")
    e.add_argument("--perception", choices=("network", "sim_oracle"),
                   help="override perception.type (sim_oracle: ground truth, a dev tool only)")
    e.add_argument("--pedestrians", type=int, help="pedestrians walking the map (default: sim.pedestrians)")
    e.add_argument("--min-steps", type=int, default=2, help="fewest route steps (default 2)")
    e.add_argument("--max-steps", type=int, default=4, help="most route steps (default 4)")
    e.add_argument("--allow-failures", type=int, default=1, help="routes that may fail (default 1: 19/20)")
    e.add_argument("--workers", type=int, default=1, help="routes run in parallel processes (default 1)")
    e.add_argument("--threads", type=int, default=0, help="inference threads per process (default: runtime's)")
    e.add_argument("--only", type=_route_numbers, metavar="K,K,...",
                   help="run only these of the N routes (numbers as the report prints them), e.g. --only 3,13")
    e.add_argument("--json", metavar="FILE", help="write the full results as JSON")
    e.add_argument("--verbose", action="store_true", help="print every event")
    e.set_defaults(func=cmd_eval_routes)

    b = groups["bench"].add_parser(
        "edge", help="edge loop per-stage timing and capture-to-subscriber latency over real Zenoh",
        description="Run the edge loop on 1080p UYVY frames (converted to 640x360 RGB) with the shipped "
                    "network, publishing predictions over a real Zenoh loopback link to a subscriber in "
                    "another session. Prints per-stage times (capture/convert, inference, filters+projection, "
                    "control, publish), the UYVY conversion, and capture-to-subscriber latency, against the "
                    "targets: non-inference <= 5 ms, UYVY <= 3 ms, latency p50 <= inference + 5 ms.")
    _common(b)
    b.add_argument("--frames", type=int, default=100, help="measured frames (default 100, after 10 warm-up)")
    b.add_argument("--convert", choices=("decimate", "area"), default="decimate",
                   help="UYVY conversion (default decimate)")
    b.add_argument("--threads", type=int, default=0, help="inference threads (default: the runtime's)")
    b.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    b.set_defaults(func=cmd_bench)
