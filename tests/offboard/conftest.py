"""Fixtures for the offboard tests: a mission service in a thread, scripted robots."""

from __future__ import annotations

import threading

import pytest

from hallnav.offboard.config import OffboardConfig, ReplanConfig
from hallnav.offboard.service import MissionService
from hallnav.shared.session import SessionConfig, open_session

from mission_rig import make_cfg
from offboard_peer import ScriptedRobot


@pytest.fixture
def cfg(tmp_path, small_map_path):
    """The pure mission machine's config on the small map (hallnav.offboard.mission, no Zenoh)."""
    return make_cfg(tmp_path, small_map_path)


@pytest.fixture
def store(cfg):
    from hallnav.offboard.store import Store

    s = Store(cfg.db)
    yield s
    s.close()


@pytest.fixture
def make_service(zenoh_hub, small_map_path, tmp_path):
    """Start a MissionService (in this process, own session on the hub); stops them all at the end."""
    _, port = zenoh_hub
    started = []

    def make(**overrides):
        fields = dict(map=str(small_map_path), db=str(tmp_path / "offboard.db"),
                      zenoh=SessionConfig.loopback(port, mode="client"), dispatch_timeout_s=1.0, resume_wait_s=0.3,
                      replan=ReplanConfig(confidence=0.8, persistence=5, cooldown_s=0.5))
        fields.update(overrides)
        service = MissionService(OffboardConfig(**fields))
        service.start()
        stop = threading.Event()
        thread = threading.Thread(target=service.run, args=(stop,), daemon=True)
        thread.start()
        started.append((service, stop, thread))
        return service

    yield make
    for service, stop, thread in started:
        stop.set()
        thread.join(5.0)
        service.close()


@pytest.fixture
def service(make_service):
    return make_service()


@pytest.fixture
def make_robot(zenoh_hub, small_map):
    _, port = zenoh_hub
    robots = []

    def make(name="r1", hallway=1, stream=True):
        robot = ScriptedRobot(name, port, small_map.hash, hallway)
        if stream:
            robot.stream()
        robots.append(robot)
        return robot

    yield make
    for robot in robots:
        robot.close()


@pytest.fixture
def operator_session(zenoh_hub):
    """A client session on the hub, as the operator CLI and dashboards open.

    Every session in these tests is a client of the hub: two peers that both
    connect to a hub (and listen nowhere) do not reach each other through it.
    """
    _, port = zenoh_hub
    session = open_session(SessionConfig.loopback(port, mode="client"))
    try:
        yield session
    finally:
        session.close()
