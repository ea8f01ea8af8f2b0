"""Simulator commands: ``hallnav bench sim``, ``hallnav edge eval-routes``, ``hallnav bench edge``.

Usage:
    hallnav bench sim                      # 300 frames at 640x360 on one core
    hallnav bench sim --frames 1000 --pedestrians 20 --map deploy/maps/default.yaml
    hallnav edge eval-routes --n 20 --seed 1                 # closed loop, shipped network
    hallnav edge eval-routes --n 3 --perception sim_oracle   # control/safety only (dev tool)
    hallnav bench edge                                       # per-stage timing, Zenoh latency

Registering also makes the simulator the provider of the edge's ``sim``
camera and body (hallnav.edge.build.register_sim), so ``hallnav edge`` with
the shipped config drives the simulated building. The dataset commands
(``hallnav dataset ...``) live in hallnav/sim/dataset_cli.py.

Exit codes: 0 ok; 1 a failed evaluation; 2 a bad config, map or model.
"""

from __future__ import annotations

import argparse
import json

from hallnav.edge.build import register_sim
from hallnav.edge.cli import add_config_options, load_from_args, setup_logging
from hallnav.shared.errors import CommandError


def _make_sim(cfg, map_):
    from hallnav.sim.simulation import make_sim

    return make_sim(cfg, map_)


def _route_numbers(text: str) -> list[int]:
    try:
        return [int(k) for k in text.split(",") if k.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected route numbers separated by commas, e.g. 3,13") from None


def cmd_eval_routes(args) -> int:
    setup_logging(args.verbose)
    cfg, map_ = load_from_args(args)
    from hallnav.sim.evaluate import check_route_numbers, eval_routes, summary_json

    if args.threads:
        cfg.perception.threads = args.threads
    if args.odometry_drift is not None:
        if args.odometry_drift < 0:
            raise CommandError(f"--odometry-drift {args.odometry_drift}: expected a multiple >= 0", 2)
        cfg.sim.odometry_drift = args.odometry_drift
    if args.no_fusion:
        cfg.positioning.fuse = False
    try:
        check_route_numbers(args.only or [], args.n)
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    if not 0.0 <= args.blocked_share <= 1.0:
        raise CommandError(f"--blocked-share {args.blocked_share}: expected a share of the routes, 0..1", 2)
    if args.buildings < 0:
        raise CommandError(f"--buildings {args.buildings}: expected a number of campuses, >= 0", 2)
    options = dict(max_steps=args.max_steps, min_steps=args.min_steps, pedestrians=args.pedestrians,
                   verbose=args.verbose, workers=args.workers, only=args.only, blocked_share=args.blocked_share,
                   scene_model=args.scene_model, wifi_model=args.wifi_model)
    if args.buildings:
        from hallnav.sim.evaluate import eval_buildings

        per = eval_buildings(cfg, args.buildings, args.building_seed, args.n, args.seed, **options)
        summaries = [s for _, s in per]
        for name, s in per:
            print(f"{name}: {s.line()}")
        routes = sum(s.routes for s in summaries)
        good = sum(s.succeeded for s in summaries)
        collisions = sum(s.collisions for s in summaries)
        intrusions, handled = sum(s.intrusions for s in summaries), sum(s.intrusions_handled for s in summaries)
        blocked = sum(s.blocked_scenarios for s in summaries)
        print(f"{len(per)} buildings: {sum(s.arrived_right_hallway for s in summaries)}/{routes} arrived in the "
              f"right hallway, {sum(s.reported_blocked for s in summaries)}/{blocked} blocked hallways reported, "
              f"{collisions} collisions, {handled}/{intrusions} path intrusions handled")
        if args.json:
            from hallnav.shared.atomic import write_text

            write_text(args.json, "[" + ",\n".join(summary_json(s) for s in summaries) + "]")
        ok = good >= routes - args.allow_failures and collisions == 0 and handled == intrusions
        return 0 if ok else 1
    summary = eval_routes(cfg, map_, n=args.n, seed=args.seed, **options)
    for r in summary.results:
        mark = "PASS" if r.passed else "FAIL"
        extra = "" if r.passed else f"  [{r.failure or ''}{'; ' + r.collisions[0] if r.collisions else ''}" \
                                    f"{'; ended in ' + str(r.final_hallway) if not r.correct_hallway else ''}]"
        err = "" if r.stop_error_m is None else f", stop error {r.stop_error_m:+.2f} m"
        replans = f", replanned {r.replans}x" if r.replans else ""
        print(f"{mark} {r.spec}: {r.sim_seconds:.0f} s sim{err}{replans}, intrusions "
              f"{sum(x.handled for x in r.intrusions)}/{len(r.intrusions)} handled{extra}")
    print(summary.line())
    print(summary.positioning_line())
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, summary_json(summary))
    need = summary.routes - args.allow_failures
    ok = summary.succeeded >= need and summary.collisions == 0 and \
        summary.intrusions_handled == summary.intrusions
    return 0 if ok else 1


def cmd_bench(args) -> int:
    setup_logging(False)
    from hallnav.sim.edge_bench import run_bench

    cfg, map_ = load_from_args(args)
    if args.threads:
        cfg.perception.threads = args.threads
    report = run_bench(cfg, map_, frames=args.frames, convert=args.convert)
    print(report.text())
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, json.dumps(report.data, indent=2))
    return 0



def register(groups) -> None:
    from hallnav.sim import bench, dataset_cli

    register_sim(_make_sim)
    p = groups["bench"].add_parser(
        "sim", help="simulator: frames rendered and labelled per second (one core)",
        description=bench.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=300, help="frames to render (default 300)")
    p.add_argument("--map", default=None, help="map file (default: deploy/maps/default.yaml)")
    p.add_argument("--seed", type=int, default=0, help="world and crowd seed (default 0)")
    p.add_argument("--pedestrians", type=int, default=12, help="pedestrians in the world (default 12)")
    p.add_argument("--no-uyvy", action="store_true", help="skip the separate 1080p UYVY conversion timing")
    p.set_defaults(func=bench.run)
    dataset_cli.register(groups)
    _register_edge(groups)


def _register_edge(groups) -> None:
    e = groups["edge"].add_parser(
        "eval-routes", help="closed-loop evaluation over random routes in the sim",
        description="Drive N random routes of the map closed-loop in the simulator (lockstep, in-process), "
                    "with pedestrians and one standing in the path per route; print per-route results and "
                    "a summary. Exit 1 unless at least N - allow-failures routes arrive in the right hallway, "
                    "with no collision and every path intrusion handled.")
    add_config_options(e)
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
    e.add_argument("--buildings", type=int, default=0, metavar="K",
                   help="run --n routes on each of K generated campuses (hallnav map generate) instead of --map")
    e.add_argument("--building-seed", type=int, default=1000, metavar="S",
                   help="the first generated campus's seed (default 1000); the others follow: S+1, S+2, ...")
    e.add_argument("--blocked-share", type=float, default=0.0, metavar="F",
                   help="in this share of routes block one hallway of the route wall to wall, one with a way "
                        "round it (default 0); the robot must report it and go round")
    e.add_argument("--odometry-drift", type=float, metavar="K",
                   help="wheel odometry error in multiples of a typical small base's (default: sim.odometry_drift, "
                        "0 = exact; 1 = ~1 %% scale, slip and heading walk)")
    e.add_argument("--scene-model", metavar="ONNX", help="paper B's scene CNN (hallnav train-scene) as a fix source")
    e.add_argument("--wifi-model", metavar="NPZ", help="paper B's WiFi 1D-CNN (models/wifi.npz) on simulated "
                                                      "scans as a fix source")
    e.add_argument("--no-fusion", action="store_true",
                   help="place arrival by raw odometry since the turn (the baseline the fusion is measured against)")
    e.add_argument("--json", metavar="FILE", help="write the full results as JSON")
    e.add_argument("--verbose", action="store_true", help="print every event")
    e.set_defaults(func=cmd_eval_routes)

    b = groups["bench"].add_parser(
        "edge", help="edge loop per-stage timing and capture-to-subscriber latency over real Zenoh",
        description="Run the edge loop on 1080p UYVY frames (converted to 640x360 RGB) with the shipped "
                    "network, publishing predictions over a real Zenoh loopback link to a subscriber in "
                    "another session. Prints per-stage times (capture/convert, inference, filters+projection, "
                    "control, publish), the UYVY conversion, capture-to-subscriber latency and paper B's A* "
                    "on the loop's costmaps (against a pure-Python A*), against the targets: non-inference "
                    "<= 8 ms with local planning, UYVY <= 3 ms, latency p50 <= inference + 5 ms, A* p50 <= 3 ms "
                    "and p95 <= 6 ms.")
    add_config_options(b)
    b.add_argument("--frames", type=int, default=100, help="measured frames (default 100, after 10 warm-up)")
    b.add_argument("--convert", choices=("decimate", "area"), default="decimate",
                   help="UYVY conversion (default decimate)")
    b.add_argument("--threads", type=int, default=0, help="inference threads (default: the runtime's)")
    b.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    b.set_defaults(func=cmd_bench)
