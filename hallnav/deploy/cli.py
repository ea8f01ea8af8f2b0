"""Deployment commands: ``hallnav router``, ``hallnav demo`` and ``hallnav bench fuzz``.

Usage:
    hallnav router --profile local          # this machine only: tcp/127.0.0.1:7447, shipped logins
    hallnav router --config /etc/hallnav/zenoh/router.json5
    hallnav router --listen tcp/127.0.0.1:7447 --check
    hallnav bench fuzz --payloads 1000000 --json fuzz.json

Handlers import zenoh lazily so that ``hallnav --help`` stays instant.
"""

from __future__ import annotations

import argparse
import logging
import sys

from hallnav.shared import profiles
from hallnav.shared.errors import CommandError


def register(groups: dict) -> None:
    """Add the deployment commands to the ``hallnav`` parser."""
    _add_router(groups["root"])
    _add_demo(groups["root"])
    _add_fuzz(groups["bench"])
    _add_chaos(groups["bench"])


def _setup_logging() -> None:
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="%(levelname)s %(name)s: %(message)s")


# ---- hallnav router ----------------------------------------------------------

def _add_router(root) -> None:
    from hallnav.deploy import router

    p = root.add_parser(
        "router",
        help="run the deployment's Zenoh router (logins + access control)",
        description=router.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", default=str(router.DEFAULT_CONFIG), metavar="PATH",
                   help="router JSON5 config (default: %(default)s)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="listen endpoint, e.g. tcp/0.0.0.0:7447; repeat for several; "
                        "replaces the config's listen.endpoints")
    profiles.add_option(p)
    p.add_argument("--check", action="store_true",
                   help="validate the config and credentials file, print the plan, exit")
    p.set_defaults(func=_router)
    sub = p.add_subparsers(dest="router_action", metavar="ACTION")
    a = sub.add_parser(
        "add-robot", help="give one robot its own login, which may act only as that robot",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Add a login edge-ROBOT with a new random password to the router's credentials file, and "
                    "write the robot's Zenoh session config (edge-ROBOT.json5 beside the router config, mode "
                    "0600). The router binds every edge-<robot> login to hallnav/<robot>/...: it may publish, "
                    "serve and hold liveliness only as that robot. Restart the router to load it; copy the "
                    "file to the robot and name it in edge.yaml (zenoh.config_file). Once every robot has "
                    "its own login, remove the shared 'edge' line from the credentials file.\n\n"
                    "example:\n  sudo hallnav router add-robot r2 --config /etc/hallnav/zenoh/router.json5")
    a.add_argument("robot", metavar="ROBOT", help="robot name, e.g. r2")
    a.add_argument("--config", default=str(router.DEFAULT_CONFIG), metavar="PATH",
                   help="router JSON5 config (default: %(default)s)")
    a.add_argument("--out", metavar="FILE", help="where to write the robot's session config "
                                                 "(default: edge-ROBOT.json5 beside the router config)")
    a.set_defaults(func=_add_robot)


def _add_robot(args: argparse.Namespace) -> int:
    from hallnav.deploy import router

    credentials, session = router.add_robot(args.config, args.robot, args.out)
    print(f"login edge-{args.robot} added to {credentials}; its session config: {session}")
    print("restart the router to load it (sudo systemctl restart hallnav-router)")
    return 0


# ---- hallnav demo ------------------------------------------------------------

def _add_demo(root) -> None:
    from hallnav.deploy import demo

    p = root.add_parser(
        "demo",
        help="run router, offboard and simulated robot(s) and send them destinations",
        description=demo.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    demo.add_arguments(p)
    p.set_defaults(func=demo.run)


# ---- hallnav bench fuzz ------------------------------------------------------

_FUZZ_MANUAL = """\
Start hallnav router (shipped router.json5: logins, access control), hallnav offboard and
one hallnav edge (robot r1 on the simulator, ground-truth perception), each its own
process on a free loopback port; then, logged in with the shipped edge and operator
configs, send N hostile payloads to every key the services subscribe to (r1's and
hostile robots' edge/prediction, status, event; edge/cmd puts) and every queryable
they serve (r1's mission/request, edge/cmd, edge/events, telemetry/**, hallnav/map): random bytes,
mutated valid messages (truncated, bit-flipped, fields removed/added/retyped, wrong v,
NaN), deep nesting, sizes up to 1 MB, hostile robot names in payloads and keys. Only
valid messages of fake robots and valid status requests are ever sent valid.

Checks, each printed PASS/FAIL: no service exits; every get is answered; no invalid
request or command is answered ok; every invalid payload is counted where the services
report it (offboard health decode_errors_by_key, fleet decode_errors and
robots_refused, the edge's bad_commands); RSS growth after a warm-up (the first 10 %)
at most --max-growth-mb; telemetry still flows; a final 'goto r1 library' arrives.
The full run is --payloads 1000000 --max-seconds 2400 (about 17 minutes on 2 cores).

examples:
  hallnav bench fuzz                                        # 100,000 payloads (the CI size)
  hallnav bench fuzz --payloads 1000000 --max-seconds 2400 --json fuzz.json   # the full run
  hallnav bench fuzz --payloads 5000 --seed 3 --logs /tmp/fuzz

exit status: 0 every check passed, 1 a check failed, 2 the deployment did not start"""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _add_fuzz(bench) -> None:
    p = bench.add_parser(
        "fuzz", help="hostile payloads against router, offboard and edge processes; every rejection counted",
        description=_FUZZ_MANUAL, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--payloads", type=_positive_int, default=100_000, metavar="N",
                   help="payloads to send, puts and gets together (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="payload generator seed (default: %(default)s)")
    p.add_argument("--max-seconds", type=float, default=600.0, metavar="S",
                   help="stop sending after S seconds (a check fails if not all were sent; default: %(default)s)")
    p.add_argument("--in-flight", type=_positive_int, default=32, metavar="N",
                   help="gets outstanding at once (default: %(default)s)")
    p.add_argument("--get-timeout", type=float, default=10.0, metavar="S",
                   help="seconds a get may wait for its first reply (default: %(default)s)")
    p.add_argument("--max-growth-mb", type=float, default=10.0, metavar="MB",
                   help="allowed RSS growth per process after the warm-up (default: %(default)s)")
    p.add_argument("--malloc-arena-max", type=int, default=1, metavar="N",
                   help="MALLOC_ARENA_MAX for the services, so that the memory check sees growth rather than "
                        "glibc's per-thread arenas filling once; 0: glibc's default (default: %(default)s)")
    p.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                   help="seconds for the deployment to come up and the offboard to see r1 (default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="also write the figures and checks as JSON")
    p.add_argument("--logs", metavar="DIR", help="keep the services' logs and database here (default: a temporary "
                                                  "folder, removed when every check passes)")
    p.set_defaults(func=_fuzz)


def _fuzz(args: argparse.Namespace) -> int:
    from hallnav.deploy import fuzz

    return fuzz.run(args)


def _router(args: argparse.Namespace) -> int:
    from hallnav.deploy import router
    from hallnav.shared import systemd

    _setup_logging()
    try:
        profile = profiles.selected(args.profile)
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    if profile is not None and not args.listen:
        args.listen = [profile.endpoint]
    if args.check:
        _config, plan = router.load_router_config(args.config, args.listen)
        print(f"{plan.config_path}: ok; {plan.summary()}")
        if plan.demo_users:
            print(f"warning: demo passwords in use for {', '.join(plan.demo_users)}", file=sys.stderr)
        return 0
    import zenoh

    zenoh.init_log_from_env_or("warn")
    stop = systemd.install_stop_handlers()
    return router.run_router(args.config, args.listen, stop)


# ---- hallnav bench chaos -----------------------------------------------------

def _add_chaos(bench) -> None:
    from hallnav.deploy import chaos

    p = bench.add_parser(
        "chaos", help="kill the offboard and the router mid-mission, stall the camera; check recovery",
        description=chaos.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    chaos.add_arguments(p)
    p.set_defaults(func=chaos.run)
