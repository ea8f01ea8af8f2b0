"""The mission service's configuration (deploy/config/offboard.yaml), validated at load.

Example::

    offboard:
      map: deploy/maps/default.yaml
      robots: any                  # or a list: [r1, r2]
      db: /var/lib/hallnav/offboard.db
      zenoh: {config_file: deploy/zenoh/offboard.json5}
      telemetry_hz: 2.0
      fleet_hz: 1.0
      dispatch_timeout_s: 2.0
      replan: {confidence: 0.8, persistence: 5, cooldown_s: 3.0, blocked_ttl_s: 300.0}

Relative paths (map, db, zenoh.config_file) are taken from the folder of the
config file that names them; on the command line, from the working directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hallnav.shared import keys
from hallnav.shared.config import load_config
from hallnav.shared.session import SessionConfig

DEFAULT_DB = "/var/lib/hallnav/offboard.db"


@dataclass
class ReplanConfig:
    """When the robot counts as confidently off its route.

    A prediction is *off route* when its filtered hallway has confidence at
    least ``confidence`` and is not among the route's remaining steps; after
    ``persistence`` consecutive such predictions the service replans from
    that hallway, at most once per ``cooldown_s``. Predictions only count once
    the robot's odometry (its status) has grown ``travel_m`` since the
    localisation last agreed with the route: a robot stopped or turning in
    place has not left its hallway, whatever the network says from there.

    An edge ``blocked`` event (no path through the hallway it drives) marks
    that physical hallway blocked for ``blocked_ttl_s``: planning avoids it
    as if it were closed, and the robot's mission is re-planned around it.
    """

    confidence: float = 0.8
    persistence: int = 5
    cooldown_s: float = 3.0
    travel_m: float = 1.0
    blocked_ttl_s: float = 300.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"confidence must be in 0..1, got {self.confidence}")
        if self.persistence < 1:
            raise ValueError(f"persistence must be >= 1 prediction, got {self.persistence}")
        if self.cooldown_s < 0:
            raise ValueError(f"cooldown_s must be >= 0, got {self.cooldown_s}")
        if self.travel_m < 0:
            raise ValueError(f"travel_m must be >= 0 m, got {self.travel_m}")
        if not 0.0 < self.blocked_ttl_s <= 86400.0:
            raise ValueError(f"blocked_ttl_s must be in (0, 86400] s, got {self.blocked_ttl_s}")


@dataclass
class OffboardConfig:
    map: str = "deploy/maps/default.yaml"
    robots: list[str] | str = "any"  # "any": every robot that appears on the network
    zenoh: SessionConfig = field(default_factory=SessionConfig)
    db: str = DEFAULT_DB
    telemetry_hz: float = 2.0  # per-robot telemetry, plus on change
    fleet_hz: float = 1.0
    dispatch_timeout_s: float = 2.0  # how long the edge has to ack a command
    link_timeout_s: float = 2.0  # no edge status for this long: link down
    offline_fail_s: float = 600.0  # a mission paused because the robot went offline fails after this
    resume_wait_s: float = 1.0  # after a robot comes back, wait this long for a localisation before re-dispatching
    replan: ReplanConfig = field(default_factory=ReplanConfig)
    max_robots: int = 100  # with robots: any, robots beyond this many are ignored (and counted)
    forget_after_s: float = 600.0  # a robot not heard from this long, offline and with no active mission, is dropped

    def __post_init__(self) -> None:
        if isinstance(self.robots, str):
            if self.robots != "any":
                raise ValueError(f"robots must be 'any' or a list of robot names, got {self.robots!r}")
        else:
            for name in self.robots:
                try:
                    keys.check_robot(name)
                except ValueError as exc:
                    raise ValueError(f"robots {exc}") from None
        for name in ("telemetry_hz", "fleet_hz"):
            if not 0.0 < getattr(self, name) <= 100.0:
                raise ValueError(f"{name} must be in (0, 100] Hz, got {getattr(self, name)}")
        for name in ("dispatch_timeout_s", "link_timeout_s", "offline_fail_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0 s, got {getattr(self, name)}")
        if not 1 <= self.max_robots <= 4096:
            raise ValueError(f"max_robots must be 1..4096, got {self.max_robots}")
        if self.forget_after_s <= 0:
            raise ValueError(f"forget_after_s must be > 0 s, got {self.forget_after_s}")
        if self.resume_wait_s < 0:
            raise ValueError(f"resume_wait_s must be >= 0 s, got {self.resume_wait_s}")
        if not self.db:
            raise ValueError("db must be a path to the SQLite file")

    def allows(self, robot: str) -> bool:
        return self.robots == "any" or robot in self.robots


PATH_FIELDS = ("map", "db", "zenoh.config_file")


def load(path: str | Path, overrides: dict | None = None) -> OffboardConfig:
    """Load ``offboard:`` from a YAML file, then ``overrides``; ConfigError names the key at fault."""
    return load_config(OffboardConfig, path, "offboard", overrides, PATH_FIELDS)
