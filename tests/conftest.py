"""Fixtures every test package shares: free ports, loopback Zenoh sessions, maps."""

from __future__ import annotations

import socket
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MAP = REPO / "deploy" / "maps" / "default.yaml"

SMALL_MAP = textwrap.dedent(
    """\
    map: small
    intersections:
      - {id: 1, xy: [0.0, 0.0]}
      - {id: 2, xy: [12.0, 0.0]}
      - {id: 3, xy: [12.0, 10.0]}
      - {id: 4, xy: [0.0, 10.0]}
    hallways:
      - {ids: [1, 2], from: 1, to: 2, width: 3.0}
      - {ids: [3, 4], from: 2, to: 3, width: 3.0}
      - {ids: [5, 6], from: 3, to: 4, width: 2.5, via: [[6.0, 12.0]]}
      - {ids: [7, 8], from: 4, to: 1, width: 3.0}
    places:
      - {name: office, hallway: 3, at: 0.5}
    """
)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def default_map_path() -> Path:
    return DEFAULT_MAP


@pytest.fixture
def small_map_path(tmp_path: Path) -> Path:
    path = tmp_path / "small.yaml"
    path.write_text(SMALL_MAP)
    return path


@pytest.fixture
def small_map(small_map_path):
    from hallnav.shared.mapfile import load_map

    return load_map(small_map_path)


@pytest.fixture
def zenoh_hub(port):
    """A listening Zenoh peer on loopback (stands in for the router); yields (session, port)."""
    from hallnav.shared.session import SessionConfig, open_session

    session = open_session(SessionConfig.loopback(port, listen=True))
    try:
        yield session, port
    finally:
        session.close()


@pytest.fixture
def zenoh_client(zenoh_hub):
    """A client session of ``zenoh_hub``: the two ends of a real link.

    A client, not a peer: in zenoh 1.x two peers that only connect to a hub
    never reach each other, while any number of clients do.
    """
    from hallnav.shared.session import SessionConfig, open_session

    _, port = zenoh_hub
    session = open_session(SessionConfig.loopback(port, mode="client"))
    try:
        yield session
    finally:
        session.close()


@pytest.fixture(scope="module")
def router():
    """One real `hallnav router` (logins and access control as shipped) for a test module (~0.5 s to start);
    tests/deploy and tests/dashboard use it."""
    import sys

    deploy_tests = str(Path(__file__).resolve().parent / "deploy")
    if deploy_tests not in sys.path:
        sys.path.insert(0, deploy_tests)
    from deploy_helpers import start_router, stop_router

    proc = start_router()
    try:
        yield proc
    finally:
        stop_router(proc)
