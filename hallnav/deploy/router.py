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
import os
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
ROUTER_HOST = "hallnav-router"   # the router's address in generated client configs, as in deploy/zenoh/*.json5
ROBOT_LOGIN_PREFIX = "edge-"   # a login "edge-r7" may act only as robot r7 (see bind_robot_logins)


@dataclass(frozen=True)
class RouterPlan:
    """What a router would run with, as checked before opening it."""

    config_path: Path
    listen: tuple[str, ...]
    users: tuple[str, ...]
    demo_users: tuple[str, ...]
    acl_rules: int
    acl_default: str | None
    robot_logins: tuple[str, ...] = ()

    def summary(self) -> str:
        acl = (f"access control {self.acl_default}-by-default, {self.acl_rules} rules"
               if self.acl_default else "NO access control")
        auth = f"{len(self.users)} logins" if self.users else "NO logins (anyone may connect)"
        bound = f"; {len(self.robot_logins)} robot logins bound to their robot" if self.robot_logins else ""
        return f"listening on {', '.join(self.listen)}; {auth}; {acl}{bound}"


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
    robots = tuple(sorted(u[len(ROBOT_LOGIN_PREFIX):] for u in users if u.startswith(ROBOT_LOGIN_PREFIX)))
    if robots and acl.get("enabled"):
        acl = bind_robot_logins(acl, robots, path)
        config.insert_json5("access_control", json.dumps(acl))
    plan = RouterPlan(
        config_path=path,
        listen=tuple(endpoints),
        users=tuple(sorted(users)),
        demo_users=tuple(sorted(u for u, p in users.items() if p.startswith(DEMO_PASSWORD_PREFIX))),
        acl_rules=len(acl.get("rules") or []),
        acl_default=acl.get("default_permission") if acl.get("enabled") else None,
        robot_logins=robots,
    )
    return config, plan


def bind_robot_logins(acl: dict, robots: tuple[str, ...], path: Path) -> dict:
    """The access control with a policy per robot login: ``edge-<r>`` gets the ``edge`` role's rules,
    each key expression ``hallnav/*/...`` narrowed to ``hallnav/<r>/...``, so one robot's credentials
    cannot publish, serve or hold liveliness as another robot (or create new ones)."""
    from hallnav.shared import keys

    rules = {r["id"]: r for r in acl.get("rules") or []}
    edge = next((p for p in acl.get("policies") or [] if p.get("id") == "edge"), None)
    if edge is None:
        raise CommandError(f"{path}: robot logins ({ROBOT_LOGIN_PREFIX}<robot>) need an access-control "
                           "policy with id 'edge' to take their rules from")
    out = dict(acl, rules=list(rules.values()), subjects=list(acl.get("subjects") or []),
               policies=list(acl.get("policies") or []))
    for robot in robots:
        try:
            keys.check_robot(robot)
        except ValueError as exc:
            raise CommandError(f"login {ROBOT_LOGIN_PREFIX}{robot}: {exc}") from None
        ids = []
        for rule_id in edge.get("rules", []):
            rule = rules[rule_id]
            narrowed = [k.replace("hallnav/*/", f"hallnav/{robot}/", 1) for k in rule["key_exprs"]]
            ids.append(f"{rule_id}@{robot}")
            out["rules"].append(dict(rule, id=ids[-1], key_exprs=narrowed))
        login = f"{ROBOT_LOGIN_PREFIX}{robot}"
        out["subjects"].append({"id": login, "usernames": [login]})
        out["policies"].append({"id": login, "subjects": [login], "rules": ids})
    return out


def add_robot(config_path: str | Path, robot: str, out: str | Path | None = None) -> tuple[Path, Path]:
    """Give ``robot`` its own login: a ``edge-<robot>`` line with a new random password in the router's
    credentials file, and the robot's Zenoh session config beside it; returns (credentials, config)."""
    import secrets

    from hallnav.shared import atomic, keys

    try:
        keys.check_robot(robot)
    except ValueError as exc:
        raise CommandError(str(exc), 2) from None
    load_router_config(config_path)                 # refuse to add to a config that would not load
    import zenoh

    dictionary = _get(zenoh.Config.from_file(str(config_path)), "transport/auth/usrpwd/dictionary_file")
    if not dictionary:
        raise CommandError(f"{config_path}: no credentials file (transport.auth.usrpwd.dictionary_file)", 2)
    credentials = Path(dictionary)
    if not credentials.is_absolute():
        credentials = Path(config_path).resolve().parent / dictionary
    login = f"{ROBOT_LOGIN_PREFIX}{robot}"
    users = read_credentials(credentials)
    if login in users:
        raise CommandError(f"{credentials}: {login} has a login already; remove its line to make a new one", 2)
    password = secrets.token_urlsafe(18)
    text = credentials.read_text(encoding="utf-8")
    mode = credentials.stat().st_mode & 0o777      # the router's user must still read it: keep its mode
    atomic.write_text(credentials, text + ("" if text.endswith("\n") or not text else "\n") + f"{login}:{password}\n")
    os.chmod(credentials, mode)
    target = Path(out) if out else Path(config_path).resolve().parent / f"{login}.json5"
    session = {"mode": "client", "connect": {"endpoints": [f"tcp/{ROUTER_HOST}:7447"]},
               "listen": {"endpoints": []}, "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
               "transport": {"auth": {"usrpwd": {"user": login, "password": password}}}}
    header = (f"// Zenoh session for robot {robot}'s `hallnav edge`: its own login, which the router lets act\n"
              f"// only as {robot} (made by `hallnav router add-robot {robot}`).\n"
              "// Set the router's address below (or pass --connect).\n")
    atomic.write_text(target, header + json.dumps(session, indent=2) + "\n")
    os.chmod(target, 0o600)                         # it holds the robot's password
    return credentials, target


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
