"""Deployment commands: ``hallnav router`` and ``hallnav demo``.

Usage:
    hallnav router --profile local          # this machine only: tcp/127.0.0.1:7447, shipped logins
    hallnav router --config /etc/hallnav/zenoh/router.json5
    hallnav router --listen tcp/127.0.0.1:7447 --check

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
