"""The Zenoh router of a hallnav deployment: where robots, the offboard service,
operators and dashboards meet, with logins and per-role access control.

Usage:
    hallnav router                                   # deploy/zenoh/router.json5
    hallnav router --config /etc/hallnav/zenoh/router.json5
    hallnav router --listen tcp/127.0.0.1:7447       # override the listen endpoints
    hallnav router --check                           # validate config + credentials, exit

This is zenoh-python opened in mode "router", so a robot image needs nothing
besides the ``hallnav`` package. Eclipse's ``zenohd -c router.json5`` reads the
same file and is the drop-in alternative (it also loads plugins such as the REST
bridge); both enforce the same logins and ACL, which live in the file, not here.

What this module adds around ``zenoh.open``:
  * relative file paths in the config (credentials, TLS keys) are resolved
    against the config file's folder, so the repo's deploy/zenoh/ runs as is;
  * the credentials file is checked before it is trusted: zenoh has no comment
    syntax there, so a line like ``# admin: see wiki`` would silently become a
    login -- refused here -- and demo passwords (``CHANGE-ME...``) are warned
    about;
  * systemd readiness, watchdog and a clean close on SIGTERM/SIGINT.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from dataclasses import dataclass
from pathlib import Path

from hallnav.shared import paths, systemd
from hallnav.shared.errors import CommandError

log = logging.getLogger(__name__)

# The deployment's config where deploy/install.sh puts it, else the shipped one.
_INSTALLED_CONFIG = Path("/etc/hallnav/zenoh/router.json5")
DEFAULT_CONFIG = _INSTALLED_CONFIG if _INSTALLED_CONFIG.is_file() else paths.shipped("deploy/zenoh/router.json5")

# Config entries that name files, resolved against the config file's folder.
PATH_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/auth/pubkey/public_key_file",
    "transport/auth/pubkey/private_key_file",
    "transport/auth/pubkey/known_keys_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
)

DEMO_PASSWORD_PREFIX = "CHANGE-ME"


@dataclass(frozen=True)
class RouterPlan:
    """What a router would run with, as checked before opening it."""

    config_path: Path
    listen: tuple[str, ...]
    users: tuple[str, ...]
    demo_users: tuple[str, ...]
    acl_rules: int
    acl_default: str | None

    def summary(self) -> str:
        acl = (f"access control {self.acl_default}-by-default, {self.acl_rules} rules"
               if self.acl_default else "NO access control")
        auth = f"{len(self.users)} logins" if self.users else "NO logins (anyone may connect)"
        return f"listening on {', '.join(self.listen)}; {auth}; {acl}"


def zenoh_error_line(exc: BaseException) -> str:
    """Zenoh's message without its Rust source location, on one line."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc))
    return " ".join(text.split())


def read_credentials(path: Path) -> dict[str, str]:
    """Parse a zenoh usrpwd dictionary (``user:password`` per line), strictly.

    Raises CommandError naming the line for what zenoh would reject or, worse,
    accept by accident (a comment line becomes a user in zenoh).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CommandError(f"cannot read credentials file {path}: {exc.strerror}") from exc
    users: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{number}"
        if line.lstrip().startswith(("#", "//")):
            raise CommandError(f"{where}: comment lines are not allowed in a zenoh credentials file "
                               "(zenoh would read them as a user:password entry)")
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise CommandError(f"{where}: expected 'user:password', got {line.strip()!r}")
        if user in users:
            raise CommandError(f"{where}: user {user!r} is listed twice")
        users[user] = password
    return users


def _get(config, key: str):
    return json.loads(config.get_json(key))


def load_router_config(config_path: str | Path, listen: list[str] | None = None):
    """Build the zenoh.Config for the router and the plan it amounts to.

    ``listen`` replaces the file's listen endpoints (tests use a free port).
    """
    import zenoh

    path = Path(config_path)
    if not path.is_file():
        raise CommandError(f"router config {path} not found (pass --config PATH to a JSON5 file)")
    try:
        config = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise CommandError(f"{path}: {zenoh_error_line(exc)}") from exc

    mode = _get(config, "mode")
    if mode not in (None, "router"):
        raise CommandError(f"{path}: mode is {mode!r}, expected \"router\"")
    config.insert_json5("mode", json.dumps("router"))

    base = path.resolve().parent
    for key in PATH_KEYS:
        value = _get(config, key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            config.insert_json5(key, json.dumps(str(base / value)))

    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    endpoints = _get(config, "listen/endpoints")
    if isinstance(endpoints, dict):  # per-mode form: {router: [...], peer: [...]}
        endpoints = endpoints.get("router", [])
    if not endpoints:
        raise CommandError(f"{path}: no listen endpoints (set listen.endpoints or pass --listen)")

    users: dict[str, str] = {}
    dictionary = _get(config, "transport/auth/usrpwd/dictionary_file")
    if dictionary:
        users = read_credentials(Path(dictionary))
        if not users:
            raise CommandError(f"{dictionary}: no 'user:password' lines")

    acl = _get(config, "access_control") or {}
    plan = RouterPlan(
        config_path=path,
        listen=tuple(endpoints),
        users=tuple(sorted(users)),
        demo_users=tuple(sorted(u for u, p in users.items() if p.startswith(DEMO_PASSWORD_PREFIX))),
        acl_rules=len(acl.get("rules") or []),
        acl_default=acl.get("default_permission") if acl.get("enabled") else None,
    )
    return config, plan


def open_router(config_path: str | Path, listen: list[str] | None = None):
    """Open the router session; returns (session, plan). The caller closes it."""
    import zenoh

    config, plan = load_router_config(config_path, listen)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        raise CommandError(f"cannot start the router ({', '.join(plan.listen)}): "
                           f"{zenoh_error_line(exc)}") from exc
    return session, plan


def run_router(config_path: str | Path, listen: list[str] | None = None,
               stop: threading.Event | None = None) -> int:
    """Serve until ``stop`` is set (by SIGTERM/SIGINT when run as a command)."""
    stop = stop if stop is not None else threading.Event()
    watchdog = systemd.Watchdog()
    session, plan = open_router(config_path, listen)
    try:
        log.info("router %s: %s", session.zid(), plan.summary())
        if plan.demo_users:
            log.warning("demo passwords in use for %s: change them in the credentials file "
                        "and in each client's config", ", ".join(plan.demo_users))
        systemd.notify_ready(f"router {session.zid()}: {plan.summary()}")
        # A short wait keeps the watchdog fed and SIGTERM handled promptly.
        period = min(1.0, watchdog.interval_s or 1.0)
        while not stop.wait(period):
            watchdog.kick()
    finally:
        systemd.notify_stopping()
        session.close()
        log.info("router closed")
    return 0
