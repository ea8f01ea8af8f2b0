"""Commands of the offboard side: the mission service, routes, operator commands, bench.

Usage::

    hallnav offboard --config deploy/config/offboard.yaml
    hallnav route deploy/maps/default.yaml 1 library
    hallnav goto r1 library --connect tcp/127.0.0.1:7447
    hallnav estop r1 --zenoh-config deploy/zenoh/operator.json5
    hallnav watch
    hallnav bench offboard --robots 50 --hz 20 --seconds 10
    hallnav offboard export-mcap --db offboard.db -o missions.mcap

Heavy imports (zenoh) happen inside the handlers, so ``hallnav --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys

from hallnav.offboard.operator import EXIT_TABLE
from hallnav.shared import paths, profiles
from hallnav.shared.errors import CommandError


def _link_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("connection")
    profiles.add_option(g)
    g.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="Zenoh router or peer to connect to (default tcp/127.0.0.1:7447, "
                        "or the endpoints of --zenoh-config)")
    g.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="Zenoh JSON5 session config, e.g. deploy/zenoh/operator.json5")
    g.add_argument("--user", default=None, help="Zenoh user name (router access control)")
    g.add_argument("--password", default=None, help="Zenoh password (with --user)")
    g.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the service or the robot (default 5)")


def _link(args: argparse.Namespace):
    from hallnav.offboard.operator import Link
    if args.timeout <= 0:
        raise CommandError(f"--timeout must be > 0 s, got {args.timeout}", 2)
    try:
        profile = profiles.selected(args.profile)
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    connect, zenoh_config = args.connect, args.zenoh_config
    if profile is not None:
        zenoh = profile.zenoh("operator")
        connect = connect or zenoh["connect"][0]
        zenoh_config = zenoh_config or zenoh["config_file"]
    return Link(connect, zenoh_config, args.user, args.password, args.timeout)


def _operator_command(root, name: str, help_: str, description: str, robot: bool = True,
                      extra: tuple[tuple[str, dict], ...] = ()) -> argparse.ArgumentParser:
    p = root.add_parser(name, help=help_, description=description, epilog=EXIT_TABLE,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    if robot:
        p.add_argument("robot", metavar="ROBOT", help="robot name, e.g. r1")
    for flag, kwargs in extra:
        p.add_argument(flag, **kwargs)
    _link_options(p)
    return p


# --- handlers ------------------------------------------------------------------


def _cmd_offboard(args: argparse.Namespace) -> int:
    import logging

    from hallnav.offboard.config import load
    from hallnav.offboard.process import run_service
    from hallnav.shared.config import ConfigError
    from hallnav.shared.mapfile import MapError

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        over: dict = {}
        profile = profiles.selected(args.profile)
        if profile is not None:
            over["db"] = profile.offboard_db
        if args.db:
            over["db"] = args.db
        zenoh_over = profiles.zenoh_overrides("offboard", args.profile, args.connect, args.zenoh_config)
        if zenoh_over:
            over["zenoh"] = zenoh_over
        cfg = load(args.config, over)
        _check_db_folder(cfg.db, made=profile is not None and not args.db)
        return run_service(cfg)
    except (ConfigError, MapError, ValueError) as exc:
        raise CommandError(str(exc), 2) from None
    except RuntimeError as exc:
        raise CommandError(str(exc), 1) from None


def _check_db_folder(db: str, made: bool) -> None:
    """The mission log's folder must exist (systemd's StateDirectory makes /var/lib/hallnav); a
    profile's own state folder is made. Never create a system folder behind the operator's back."""
    import logging
    from pathlib import Path

    folder = Path(db).parent
    if made:
        folder.mkdir(parents=True, exist_ok=True)
    if not folder.is_dir():
        raise CommandError(f"db: folder {folder} does not exist; pass --db FILE, use --profile local, "
                           "or install the service with deploy/install.sh", 2)
    logging.getLogger("hallnav.offboard").info("mission log: %s", db)


def _cmd_export_mcap(args: argparse.Namespace) -> int:
    from hallnav.offboard.export import ExportError, export_mcap, parse_time
    from hallnav.shared.mcaplog import McapFileError

    try:
        since = parse_time(args.since) if args.since else None
        until = parse_time(args.until) if args.until else None
        counts = export_mcap(args.db, args.out, robot=args.robot, since=since, until=until)
    except (ExportError, McapFileError) as exc:
        raise CommandError(str(exc), 2) from None
    except ImportError as exc:
        raise CommandError(f"export-mcap needs the ros2 extra (pip install 'hallnav[ros2]'): {exc}", 1) from None
    print(f"{args.out}: " + ", ".join(f"{n} on {t}" for t, n in counts.items()))
    return 0


def _cmd_route(args: argparse.Namespace) -> int:
    from hallnav.shared import route as planner
    from hallnav.shared.mapfile import MapError, load_map

    try:
        m = load_map(args.map)
    except MapError as exc:
        raise CommandError(str(exc), 2) from None
    if args.at is not None and not 0.0 <= args.at <= 1.0:
        raise CommandError(f"--at must be a fraction 0..1 of hallway {args.start}, got {args.at}", 2)
    if not args.robot_radius >= 0.0:
        raise CommandError(f"--robot-radius must be >= 0 m, got {args.robot_radius}", 2)
    try:
        plan = planner.plan_route(m, args.start, args.dest, args.closed or (), start_at=args.at)
    except planner.UnknownDestination as exc:
        raise CommandError(str(exc), 3) from None
    except planner.UnknownStart as exc:
        raise CommandError(str(exc), 2) from None
    except planner.NoRoute as exc:
        raise CommandError(str(exc), 5) from None
    print(planner.format_plan(m, plan))
    place = m.places.get(str(args.dest).strip())
    if place is not None:
        last = m.directed[plan.dest]
        side = "its own direction" if plan.dest == place.hallway else f"the reverse of hallway {place.hallway}"
        print(f"place {place.name!r} reached along hallway {plan.dest} (from intersection {last.start}, "
              f"{side})")
    if m.occupancy_path is None:
        if args.path_out:
            raise CommandError(f"--path-out: map {args.map} has no occupancy grid (no 'occupancy' key)", 2)
        return 0
    return _metric_path(m, plan, args)


def _metric_path(m, plan, args: argparse.Namespace) -> int:
    """The metric path across the map's occupancy grid from the robot's point to the destination's."""
    from hallnav.shared.atomic import write_json
    from hallnav.shared.mapfile import MapError
    from hallnav.shared.occupancy import path_length, plan_path

    first = m.directed[args.start]
    start_xy = first.point_at((args.at or 0.0) * first.length)
    last = m.directed[plan.dest]
    goal_xy = last.point_at((1.0 if plan.stop_at is None else plan.stop_at) * last.length)
    try:
        grid = m.occupancy
        path = plan_path(grid, start_xy, goal_xy, args.robot_radius)
    except (MapError, ValueError) as exc:
        raise CommandError(f"metric path: {exc}", 2) from None
    ends = f"({start_xy[0]:.2f}, {start_xy[1]:.2f}) -> ({goal_xy[0]:.2f}, {goal_xy[1]:.2f}) m"
    if path is None:
        raise CommandError(f"no metric path {ends} on {m.occupancy_path} with robot radius "
                           f"{args.robot_radius} m: the goal is unreachable or inside an obstacle's inflation", 5)
    length = path_length(path)
    straight = float(((goal_xy - start_xy) ** 2).sum() ** 0.5)
    print(f"metric path {ends} on {m.occupancy_path.name}: {length:.1f} m ({straight:.1f} m straight), "
          f"{len(path)} waypoints, robot radius {args.robot_radius} m")
    if args.path_out:
        try:
            write_json(args.path_out, {"map": m.name, "hash": m.hash, "occupancy": str(m.occupancy_path),
                                       "robot_radius_m": args.robot_radius, "length_m": round(length, 3),
                                       "waypoints": [[round(float(x), 3), round(float(y), 3)] for x, y in path]})
        except OSError as exc:
            raise CommandError(f"--path-out {args.path_out}: cannot write ({exc.strerror})", 1) from None
        print(f"wrote {args.path_out}")
    return 0


def _mission(op: str, what: str):
    def handler(args: argparse.Namespace) -> int:
        from hallnav.offboard.operator import EXIT_OFFBOARD_UNREACHABLE, Operator, print_reply
        with Operator(_link(args)) as operator:
            try:
                reply = operator.request(args.robot, op, dest=getattr(args, "dest", None))
            except CommandError as exc:
                if op != "reset" or exc.code != EXIT_OFFBOARD_UNREACHABLE:
                    raise
                # A latched e-stop must be clearable while the service is down, as estop is: straight to
                # the edge (the router lets only operators command it); its safety_clear event says so.
                operator.edge_command(args.robot, "reset")
                print(f"hallnav reset: note: {exc}; reset sent straight to the edge", file=sys.stderr)
                print(f"{args.robot}: e-stop reset acknowledged by the edge")
                return 0
            print_reply(reply, what)
        return 0
    return handler


def _cmd_estop(args: argparse.Namespace) -> int:
    from hallnav.offboard.operator import Operator
    with Operator(_link(args)) as operator:
        # The edge first: it is what stops the robot, and it needs no offboard.
        try:
            operator.edge_command(args.robot, "estop")
        finally:
            try:
                operator.request(args.robot, "estop", timeout=min(args.timeout, 2.0))
            except CommandError as exc:
                print(f"hallnav estop: note: mission service: {exc}", file=sys.stderr)
        print(f"{args.robot}: emergency stop acknowledged by the edge (latched until 'hallnav reset {args.robot}')")
    return 0


def _cmd_voice(kind: str):
    def handler(args: argparse.Namespace) -> int:
        from hallnav.offboard.operator import Operator
        with Operator(_link(args)) as operator:
            operator.edge_command(args.robot, kind)
        print(f"{args.robot}: voice {'muted' if kind == 'mute' else 'unmuted'} (acknowledged by the edge)")
        return 0
    return handler


def _cmd_hallway(op: str):
    def handler(args: argparse.Namespace) -> int:
        from hallnav.offboard.operator import FLEET_ROBOT, Operator
        with Operator(_link(args)) as operator:
            reply = operator.request(FLEET_ROBOT, op, hallway=args.hallway)
            print(f"{reply.reason} {reply.detail}".strip())
        return 0
    return handler


def _cmd_status(args: argparse.Namespace) -> int:
    import json

    from hallnav.offboard.operator import Operator, summary_lines
    with Operator(_link(args)) as operator:
        values = operator.telemetry(args.robot)
    if args.json:
        for (robot, kind), value in sorted(values.items()):
            print(json.dumps({"robot": robot, "kind": kind, "value": value}))
    else:
        for line in summary_lines(values) or ["no robots"]:
            print(line)
    return 0


def _cmd_watch(args: argparse.Namespace) -> int:
    from hallnav.offboard.operator import Operator, watch
    if args.count is not None and args.count < 1:
        raise CommandError(f"--count must be >= 1, got {args.count}", 2)
    with Operator(_link(args)) as operator:
        return watch(operator, args.robot, args.once, args.count)


def _cmd_bench(args: argparse.Namespace) -> int:
    from hallnav.offboard.bench import run_bench
    return run_bench(args)


def _hallway_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a directed hallway ID 1..63, got {text!r}") from None
    if not 1 <= value <= 63:
        raise argparse.ArgumentTypeError(f"expected a directed hallway ID 1..63, got {value}")
    return value


def _module_doc(module: str) -> str:
    """A command module's docstring, read without importing it (so --help stays instant)."""
    import ast
    from pathlib import Path

    return ast.get_docstring(ast.parse(Path(__file__).with_name(f"{module}.py").read_text())) or ""


def register(groups: dict) -> None:
    root = groups["root"]

    p = root.add_parser(
        "offboard", help="run the mission service (plans, dispatches, tracks, telemetry)",
        description=("Run the mission service: answers hallnav/<r>/mission/request, plans routes on the map, "
                     "dispatches them to the robots' edges, tracks progress, replans, publishes JSON telemetry "
                     "and logs missions, events and operator commands to SQLite. Stops on SIGTERM/SIGINT.\n\n"
                     "examples:\n"
                     "  hallnav offboard --profile local          "
                     "# on this machine, with hallnav router --profile local\n"
                     "  hallnav offboard --config /etc/hallnav/offboard.yaml\n"
                     "  hallnav offboard --config deploy/config/offboard.yaml --db /tmp/offboard.db "
                     "--connect tcp/10.0.0.5:7447"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE", default=str(paths.shipped("deploy/config/offboard.yaml")),
                   help="offboard YAML config (default: the shipped deploy/config/offboard.yaml)")
    p.add_argument("--db", default=None, metavar="FILE",
                   help="SQLite file (overrides the config's db; with --profile local: "
                        f"{profiles.PROFILES['local'].offboard_db})")
    profiles.add_link_options(p, "offboard")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.set_defaults(func=_cmd_offboard)
    actions = p.add_subparsers(dest="offboard_action", metavar="ACTION")
    e = actions.add_parser("export-mcap", help="the mission log (missions, events, operator commands) as MCAP",
                           description=_module_doc("export"), formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("--db", required=True, metavar="FILE", help="the mission service's SQLite log")
    e.add_argument("-o", "--out", required=True, metavar="OUT.mcap", help="the MCAP file to write")
    e.add_argument("--robot", help="only this robot's missions, events and commands")
    e.add_argument("--since", metavar="TIME", help="from this time (Unix seconds or ISO 8601, UTC by default)")
    e.add_argument("--until", metavar="TIME", help="up to this time")
    e.set_defaults(func=_cmd_export_mcap)

    p = root.add_parser(
        "route", help="print the shortest route between two hallways of a map",
        description=("Plan a route offline and print it: one line per step with the turn at its end, and the "
                     "total length (the current hallway counts in full; with --at, from that fraction of it, "
                     "and the plan may start by turning back in place). A place is reached from whichever "
                     "direction is shorter; the line after the plan says which.\n\n"
                     "Where the map has an occupancy grid (its 'occupancy' key), the metric path from the "
                     "robot's point (hallway FROM at --at, else its start) to the destination's point (the "
                     "place, else the destination hallway's end) is planned across it with paper B's A* "
                     "and printed: its length and number of waypoints; --path-out writes the waypoints.\n\n"
                     "examples:\n"
                     "  hallnav route deploy/maps/default.yaml 1 library --closed 25\n"
                     "  hallnav route deploy/maps/default.yaml 1 library --at 0.8\n"
                     "  hallnav route deploy/maps/plaza.yaml 1 cafe --path-out path.json\n\n"
                     "exit status: 0 ok, 2 bad map, start hallway or option, 3 unknown destination, "
                     "5 no route (or no metric path)"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("map", metavar="MAP", help="map YAML file")
    p.add_argument("start", metavar="FROM", type=_hallway_id, help="directed hallway ID the robot is in")
    p.add_argument("dest", metavar="TO", help="directed hallway ID or place name")
    p.add_argument("--closed", type=_hallway_id, nargs="*", metavar="ID", help="closed hallways (either ID)")
    p.add_argument("--at", type=float, metavar="F", default=None,
                   help="fraction 0..1 of hallway FROM the robot is at (default: not known; the hallway counts "
                        "in full and the plan never turns back)")
    p.add_argument("--robot-radius", type=float, metavar="M", default=0.45,
                   help="metres kept clear of obstacles on the occupancy grid (default 0.45: the 0.6 m robot's "
                        "half-width and the 0.15 m side margin)")
    p.add_argument("--path-out", metavar="FILE.json", default=None,
                   help="write the metric path's waypoints (metres) as JSON (maps with an occupancy grid)")
    p.set_defaults(func=_cmd_route)

    dest_arg = (("dest", {"metavar": "DEST", "help": "directed hallway ID or place name of the map"}),)
    for name, op, help_, what in (
            ("goto", "goto", "send a robot to a hallway or place", "dispatched"),
            ("cancel", "cancel", "cancel a robot's mission", "mission canceled"),
            ("pause", "pause", "pause a robot's mission (it stops, keeps the destination)", "paused"),
            ("resume", "resume", "resume a paused mission", "resumed"),
            ("stop", "stop", "stop the robot (mission paused; resume continues)", "stopped"),
            ("reset", "reset", "clear a latched emergency stop on the edge", "reset")):
        p = _operator_command(root, name, help_,
                              f"{help_[0].upper()}{help_[1:]}, through the mission service.\n\n"
                              f"example: hallnav {name} r1{' library' if name == 'goto' else ''}",
                              extra=dest_arg if name == "goto" else ())
        p.set_defaults(func=_mission(op, what))

    p = _operator_command(root, "estop", "emergency stop, straight to the robot's edge (and the service)",
                          "Emergency stop: sent straight to the edge's cmd queryable, so it works while the "
                          "mission service is down, and to the mission service (the mission fails). Exit 0 "
                          "when the edge acknowledged; the stop latches until 'hallnav reset ROBOT'.\n\n"
                          "example: hallnav estop r1")
    p.set_defaults(func=_cmd_estop)

    for name, what in (("mute", "silence"), ("unmute", "give back")):
        marked = ", marked muted" if name == "mute" else ""
        p = _operator_command(root, name, f"{what} a guide robot's voice", f"{what.capitalize()} the voice of a "
                              "robot in guide mode (edge.guide.enabled), straight to its edge. Its announcements "
                              f"stay on hallnav/<robot>/guide/announce for a phone or a wearable{marked}. "
                              "Refused (exit 7) by a robot not in guide mode.\n\n"
                              f"example: hallnav {name} r1")
        p.set_defaults(func=_cmd_voice(name))

    hallway_help = {
        "close-hallway": ("close a hallway (both directions): routes avoid it",
                          "Close a physical hallway (give either directed ID): routes avoid it, and every mission "
                          "whose remaining route uses it is replanned."),
        "open-hallway": ("reopen a closed hallway (both directions) for planning",
                         "Reopen a physical hallway closed with close-hallway (give either directed ID): "
                         "routes may use it again; missions already underway keep their route."),
    }
    for name, op in (("close-hallway", "close_hallway"), ("open-hallway", "open_hallway")):
        short, long_ = hallway_help[name]
        p = _operator_command(root, name, short, f"{long_}\n\nexample: hallnav {name} 25", robot=False,
                              extra=(("hallway", {"metavar": "ID", "type": _hallway_id,
                                                  "help": "directed hallway ID"}),))
        p.set_defaults(func=_cmd_hallway(op))

    p = _operator_command(root, "status", "latest telemetry of one robot or all",
                          "Print the mission service's latest telemetry (pose, mission, safety, health), one "
                          "line per robot, or JSON with --json.\n\nexample: hallnav status r1", robot=False,
                          extra=(("robot", {"metavar": "ROBOT", "nargs": "?", "help": "robot name (default: all)"}),
                                 ("--json", {"action": "store_true", "help": "print JSON lines"})))
    p.set_defaults(func=_cmd_status)

    p = _operator_command(root, "watch", "live view of the telemetry (refreshes in place)",
                          "Live view of hallnav/<r>/telemetry/*: one line per robot, redrawn in place on a "
                          "terminal. --once prints one snapshot; --count N prints N samples as JSON lines "
                          "(for scripts).\n\nexample: hallnav watch r1 --count 4", robot=False,
                          extra=(("robot", {"metavar": "ROBOT", "nargs": "?", "help": "robot name (default: all)"}),
                                 ("--once", {"action": "store_true", "help": "print one snapshot and exit"}),
                                 ("--count", {"type": int, "metavar": "N", "help": "exit after N samples"})))
    p.set_defaults(func=_cmd_watch)

    p = groups["bench"].add_parser(
        "offboard", help="mission service under N simulated robots",
        description=("Start a mission service in a subprocess and N simulated robots (real Zenoh sessions on "
                     "loopback, in this process) publishing predictions at --hz and status at 5 Hz; report "
                     "messages/s handled, drops (published vs counted by the service), the service's CPU "
                     "(cores, from /proc) and prediction latency p50/p99 (capture to handling).\n\n"
                     "example: hallnav bench offboard --robots 50 --hz 20 --seconds 10"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--hz", type=float, default=20.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--sessions", type=int, default=None,
                   help="Zenoh sessions for the robots (default: one per robot)")
    p.add_argument("--map", default=None, help="map file (default: deploy/maps/default.yaml)")
    p.set_defaults(func=_cmd_bench)
