"""Connection profiles: one word that sets where every process connects and how it logs in.

``local`` runs the whole system by hand on one machine: the router listens on
``tcp/127.0.0.1:7447`` (``$HALLNAV_LOCAL_ENDPOINT`` to move it) with the
shipped access control, and every service and operator command connects there
with its shipped login (deploy/zenoh/*.json5, demo passwords); the mission log
goes to ``~/.local/state/hallnav/offboard.db``. ``--profile local`` on any
command, or ``HALLNAV_PROFILE=local`` in the environment, selects it; explicit
``--connect`` / ``--zenoh-config`` / ``--db`` still win.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from hallnav.shared import paths

ENV = "HALLNAV_PROFILE"
LOCAL_ENDPOINT_ENV = "HALLNAV_LOCAL_ENDPOINT"
ROLES = ("edge", "offboard", "operator", "dashboard")


@dataclass(frozen=True)
class Profile:
    name: str
    endpoint: str            # the router's endpoint: it listens there, everyone else connects there
    offboard_db: str         # where the mission service keeps its SQLite log under this profile

    def zenoh(self, role: str) -> dict:
        """The ``zenoh:`` config section of ``role`` (edge, offboard, operator, dashboard)."""
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}: expected one of {', '.join(ROLES)}")
        return {"mode": "client", "connect": [self.endpoint],
                "config_file": str(paths.shipped(f"deploy/zenoh/{role}.json5"))}


PROFILES = {
    "local": Profile("local", "tcp/127.0.0.1:7447", "~/.local/state/hallnav/offboard.db"),
}


def _local() -> Profile:
    endpoint = os.environ.get(LOCAL_ENDPOINT_ENV) or PROFILES["local"].endpoint
    if not endpoint.startswith(("tcp/127.", "tcp/localhost:", "tcp/[::1]:")):
        raise ValueError(f"{LOCAL_ENDPOINT_ENV}: {endpoint!r} is not a loopback endpoint like tcp/127.0.0.1:7447")
    return Profile("local", endpoint, PROFILES["local"].offboard_db)


def selected(name: str | None) -> Profile | None:
    """The profile ``name`` (a --profile value), else $HALLNAV_PROFILE, else None."""
    name = name or os.environ.get(ENV) or None
    if name is None:
        return None
    if name not in PROFILES:
        raise ValueError(f"{ENV}: unknown profile {name!r}; expected one of {', '.join(PROFILES)}")
    return _local() if name == "local" else PROFILES[name]


def add_option(parser) -> None:
    """``--profile NAME`` on an argparse parser."""
    parser.add_argument("--profile", choices=sorted(PROFILES), default=None,
                        help=f"connection profile (also ${ENV}); 'local': everything on this machine, "
                             "router on tcp/127.0.0.1:7447, shipped logins")


def zenoh_overrides(role: str, profile: str | None = None, connect: list[str] | None = None,
                    zenoh_config: str | None = None) -> dict:
    """The ``zenoh:`` overrides of a service's command line: profile first, explicit options over it."""
    out: dict = {}
    chosen = selected(profile)
    if chosen is not None:
        out.update(chosen.zenoh(role))
    if zenoh_config:
        out["config_file"] = zenoh_config
    if connect:
        out["connect"] = list(connect)
    return out


def add_link_options(parser, role: str) -> None:
    """``--profile``, ``--connect`` and ``--zenoh-config``, as every service and command takes them."""
    add_option(parser)
    parser.add_argument("--connect", metavar="ENDPOINT", action="append",
                        help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable; "
                             "overrides the config's)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help=f"Zenoh JSON5 session config with the login, e.g. deploy/zenoh/{role}.json5")
