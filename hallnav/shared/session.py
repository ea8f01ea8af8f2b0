"""The one place in shared/ that imports zenoh: open a configured session.

Usage::

    from hallnav.shared.session import SessionConfig, open_session
    cfg = SessionConfig(mode="peer", connect=["tcp/127.0.0.1:7447"])
    with open_session(cfg) as session:
        ...

``SessionConfig`` is also the ``zenoh:`` section of every service config
(edge.yaml, offboard.yaml). A ``config_file`` (a Zenoh JSON5 config, e.g.
deploy/zenoh/edge.json5) is loaded first; the other fields override it, so a
test can reuse a deploy config on a free port.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

MODES = ("peer", "client", "router")


@dataclass
class SessionConfig:
    """How to open a session. ``mode`` None means the config file's mode, or peer.

    Services that go through a router must be ``client``s: in zenoh 1.x two
    peers attached to one router exchange nothing through it.
    """

    mode: str | None = None
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    config_file: str | None = None
    user: str | None = None
    password: str | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        for endpoint in [*self.listen, *self.connect]:
            if "/" not in endpoint:
                raise ValueError(f"endpoint {endpoint!r} is not a Zenoh locator like tcp/127.0.0.1:7447")
        if (self.user is None) != (self.password is None):
            raise ValueError("user: user and password must be given together")
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ValueError(f"config_file: no such Zenoh config file {self.config_file!r}")

    @classmethod
    def loopback(cls, port: int, listen: bool = False, **kwargs) -> SessionConfig:
        """A session on 127.0.0.1:port that listens there, or connects there."""
        endpoint = f"tcp/127.0.0.1:{port}"
        if listen:
            return cls(listen=[endpoint], **kwargs)
        return cls(connect=[endpoint], **kwargs)

    def to_zenoh(self) -> zenoh.Config:
        config = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        if self.mode is not None or not self.config_file:
            config.insert_json5("mode", json.dumps(self.mode or "peer"))
        if self.listen or not self.config_file:
            config.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect or not self.config_file:
            config.insert_json5("connect/endpoints", json.dumps(self.connect))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.user is not None:
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password))
        return config


def open_session(cfg: SessionConfig) -> zenoh.Session:
    """Open a Zenoh session; raises RuntimeError with one line that says why on failure."""
    config = cfg.to_zenoh()
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise RuntimeError(_why_not_open(cfg, config, exc)) from None


def _why_not_open(cfg: SessionConfig, config: zenoh.Config, exc: Exception) -> str:
    """Tell "nobody listens there" from "the router refused this login" (zenoh says neither)."""
    endpoints = _json_value(config, "connect/endpoints") or []
    user = _json_value(config, "transport/auth/usrpwd/user")
    source = f" (from {cfg.config_file})" if cfg.config_file else ""
    reachable = [e for e in endpoints if _tcp_reachable(e)]
    if endpoints and not reachable:
        return (f"cannot open Zenoh session: nothing listens at {', '.join(endpoints)}; "
                "start the router (hallnav router) or fix --connect")
    if reachable:
        login = f"user {user!r}{source}" if user else f"no login{source}"
        return (f"cannot open Zenoh session: the router at {reachable[0]} refused it with {login}; "
                "check user and password (--zenoh-config FILE with the role's login, or --profile local)")
    where = ", ".join(cfg.listen) or cfg.config_file or "default endpoints"
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return f"cannot open Zenoh session ({cfg.mode or 'mode from file'}, {where}): {first}"


def _json_value(config: zenoh.Config, key: str):
    try:
        return json.loads(config.get_json(key))
    except Exception:   # the key is absent from this config
        return None


def _tcp_reachable(endpoint: str, timeout: float = 0.5) -> bool:
    """Whether a TCP/TLS endpoint accepts a connection (other protocols: unknown, assume yes)."""
    import socket

    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return True
    host, _, port = address.split("#")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def payload_bytes(sample_or_query) -> bytes:
    """The payload of a sample, query or reply as bytes (b'' when it has none)."""
    payload = getattr(sample_or_query, "payload", None)
    return b"" if payload is None else payload.to_bytes()


JSON = zenoh.Encoding.APPLICATION_JSON
BYTES = zenoh.Encoding.APPLICATION_OCTET_STREAM


def declare_publisher(session: zenoh.Session, key: str, profile: str) -> zenoh.Publisher:
    """A publisher with the QoS that DESIGN.md's key table gives ``profile``.

    - ``latest``: per-frame data (predictions): best effort, congestion DROP,
      express — a late frame is worth nothing, a blocked camera loop is dangerous.
    - ``reliable``: status and telemetry: reliable, DROP under congestion.
    - ``event``: events: reliable, congestion BLOCK — an event is never dropped.
    """
    if profile == "latest":
        return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                         express=True, reliability=zenoh.Reliability.BEST_EFFORT)
    if profile == "reliable":
        return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                         reliability=zenoh.Reliability.RELIABLE)
    if profile == "event":
        return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                         reliability=zenoh.Reliability.RELIABLE,
                                         priority=zenoh.Priority.INTERACTIVE_HIGH)
    if profile == "json":
        return session.declare_publisher(key, encoding=JSON, congestion_control=zenoh.CongestionControl.DROP,
                                         reliability=zenoh.Reliability.RELIABLE)
    raise ValueError(f"unknown publisher profile {profile!r}: expected latest, reliable, event or json")
