"""Logins and access control of the shipped router config, through a real router.

Every identity opens its shipped deploy/zenoh/<role>.json5 (edge and offboard
as peers, operator and dashboard as clients) against a `hallnav router`
process. Each "cannot" test first shows the same path working for an identity
that may use it, so that "nothing arrived" means "denied", not "too early".
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import time

import pytest

from hallnav.shared import keys
from hallnav.shared.session import SessionConfig, open_session, payload_bytes

from deploy_helpers import (
    SETTLE_S,
    ZENOH_DIR,
    collect,
    drain,
    put_until_received,
    role_config,
    start_router,
    stop_router,
)


def wait_until(predicate, timeout: float = 5.0, every: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    return predicate()


def ask(session, key: str, payload: bytes = b"", timeout: float = 0.5) -> list[bytes]:
    """Payloads of the OK replies to one query."""
    return [payload_bytes(reply.ok) for reply in session.get(key, payload=payload, timeout=timeout)
            if reply.ok is not None]


def ask_until(session, key: str, payload: bytes = b"", timeout: float = 5.0) -> list[bytes]:
    """Query until some reply comes back (declarations propagate asynchronously)."""
    return wait_until(lambda: ask(session, key, payload, timeout=0.5), timeout, every=0.0)





def queryable(session, key: str, answer: bytes, log: list | None = None):
    def handle(query):
        if log is not None:
            log.append(payload_bytes(query))
        query.reply(key, answer + b":" + payload_bytes(query))
    return session.declare_queryable(key, handle)


# ---- logins ------------------------------------------------------------------

def test_router_reports_ready_and_feeds_the_watchdog(router):
    ready = next(m for m in router.messages if m.startswith(b"READY=1"))
    assert b"access control deny-by-default" in ready
    before = sum(m == b"WATCHDOG=1" for m in router.messages)
    router.read_notify(1.0)  # WATCHDOG_USEC=0.4 s: a kick every 0.2 s
    assert sum(m == b"WATCHDOG=1" for m in router.messages) - before >= 3


def test_client_without_or_with_wrong_credentials_is_refused(router):
    with pytest.raises(RuntimeError, match="cannot open Zenoh session"):
        open_session(SessionConfig(mode="client", connect=[router.endpoint]))
    with pytest.raises(RuntimeError, match="cannot open Zenoh session"):
        open_session(role_config("dashboard", router.endpoint, user="dashboard", password="guess"))
    # ...while the right password opens a session routed by that router.
    good = open_session(role_config("dashboard", router.endpoint))
    try:
        assert len(good.info.routers_zid()) == 1
    finally:
        good.close()


def test_peer_without_credentials_gets_no_link_and_no_data(router, sessions):
    # A peer's open does not fail when it cannot connect; it must stay alone.
    intruder = open_session(SessionConfig(mode="peer", connect=[router.endpoint]))
    try:
        sub, got = collect(intruder, keys.FLEET_TELEMETRY)
        dash_sub, dash_got = collect(sessions["dashboard"], keys.FLEET_TELEMETRY)
        put_until_received(sessions["offboard"], keys.FLEET_TELEMETRY, b'{"robots": 1}', dash_got)
        time.sleep(SETTLE_S)
        assert intruder.info.routers_zid() == []
        assert intruder.info.peers_zid() == []
        assert drain(got) == []
        sub.undeclare()
        dash_sub.undeclare()
    finally:
        intruder.close()


# ---- commanding a robot -------------------------------------------------------

def test_operator_can_command_the_edge_and_request_missions(sessions):
    edge_q = queryable(sessions["edge"], keys.cmd("r1"), b"ack")
    mission_q = queryable(sessions["offboard"], keys.mission_request("r1"), b"mission")
    try:
        assert ask_until(sessions["operator"], keys.cmd("r1"), b"stop") == [b"ack:stop"]
        assert ask_until(sessions["operator"], keys.mission_request("r1"), b"library") == [b"mission:library"]
        # The offboard commands robots too (it dispatches routes).
        assert ask_until(sessions["offboard"], keys.cmd("r1"), b"route") == [b"ack:route"]
    finally:
        edge_q.undeclare()
        mission_q.undeclare()


def test_dashboard_cannot_query_the_edge_cmd_or_mission_request(sessions):
    seen_by_edge: list[bytes] = []
    edge_q = queryable(sessions["edge"], keys.cmd("r2"), b"ack", seen_by_edge)
    mission_q = queryable(sessions["offboard"], keys.mission_request("r2"), b"mission")
    try:
        assert ask_until(sessions["operator"], keys.cmd("r2"), b"op") == [b"ack:op"]
        assert ask_until(sessions["operator"], keys.mission_request("r2"), b"op") == [b"mission:op"]
        assert ask(sessions["dashboard"], keys.cmd("r2"), b"dash-estop") == []
        assert ask(sessions["dashboard"], keys.mission_request("r2"), b"dash-goto") == []
        assert b"dash-estop" not in seen_by_edge  # denied at the router, never reached the robot
    finally:
        edge_q.undeclare()
        mission_q.undeclare()


def test_dashboard_put_on_edge_cmd_is_not_delivered(sessions):
    sub, got = collect(sessions["edge"], keys.cmd("r3"))
    try:
        sessions["dashboard"].put(keys.cmd("r3"), b"from-dashboard")
        arrived = put_until_received(sessions["operator"], keys.cmd("r3"), b"from-operator", got)
        sessions["dashboard"].put(keys.cmd("r3"), b"from-dashboard")
        time.sleep(SETTLE_S)
        arrived += drain(got)
        assert b"from-dashboard" not in arrived
    finally:
        sub.undeclare()


def test_dashboard_cannot_pose_as_the_robot(sessions):
    # A queryable the dashboard declares on a robot's cmd key never gets queries.
    fake_log: list[bytes] = []
    fake = queryable(sessions["dashboard"], keys.cmd("r4"), b"fake-ack", fake_log)
    real = queryable(sessions["edge"], keys.cmd("r4"), b"ack")
    try:
        assert ask_until(sessions["operator"], keys.cmd("r4"), b"go") == [b"ack:go"]
        assert ask(sessions["operator"], keys.cmd("r4"), b"again") == [b"ack:again"]
        assert fake_log == []
    finally:
        fake.undeclare()
        real.undeclare()


# ---- telemetry -----------------------------------------------------------------

def test_dashboard_reads_telemetry_fleet_and_map(sessions):
    pose = json.dumps({"robot": "r5", "x": 1.0}).encode()
    tel_sub, tel_got = collect(sessions["dashboard"], keys.ANY_TELEMETRY)
    fleet_sub, fleet_got = collect(sessions["dashboard"], keys.FLEET_TELEMETRY)
    map_q = queryable(sessions["offboard"], keys.MAP, b"map")
    latest_q = queryable(sessions["offboard"], keys.telemetry_all("r5"), b"latest")
    try:
        put_until_received(sessions["offboard"], keys.telemetry("r5", "pose"), pose, tel_got)
        put_until_received(sessions["offboard"], keys.FLEET_TELEMETRY, b'{"r5": "ok"}', fleet_got)
        assert ask_until(sessions["dashboard"], keys.MAP) == [b"map:"]
        assert ask_until(sessions["dashboard"], keys.telemetry("r5", "pose")) == [b"latest:"]
    finally:
        for entity in (tel_sub, fleet_sub, map_q, latest_q):
            entity.undeclare()


def test_dashboard_does_not_see_the_robot_link(sessions):
    dash_sub, dash_got = collect(sessions["dashboard"], keys.ANY_PREDICTION)
    off_sub, off_got = collect(sessions["offboard"], keys.ANY_PREDICTION)
    try:
        put_until_received(sessions["edge"], keys.prediction("r6"), b"prediction", off_got)
        time.sleep(SETTLE_S)
        assert drain(dash_got) == []
    finally:
        dash_sub.undeclare()
        off_sub.undeclare()


def test_edge_cannot_publish_telemetry_or_serve_missions(sessions):
    sub, got = collect(sessions["dashboard"], keys.telemetry("r7", "pose"))
    fake = queryable(sessions["edge"], keys.mission_request("r7"), b"edge-fake")
    real = queryable(sessions["offboard"], keys.mission_request("r7"), b"mission")
    try:
        sessions["edge"].put(keys.telemetry("r7", "pose"), b"edge-fake")
        arrived = put_until_received(sessions["offboard"], keys.telemetry("r7", "pose"), b"real", got)
        time.sleep(SETTLE_S)
        assert b"edge-fake" not in arrived + drain(got)
        assert ask_until(sessions["operator"], keys.mission_request("r7"), b"q") == [b"mission:q"]
    finally:
        for entity in (sub, fake, real):
            entity.undeclare()


def test_only_the_edge_speaks_for_a_robot(sessions):
    # A dashboard login reads a guide robot's announcements; it cannot put words in its mouth.
    sub, got = collect(sessions["operator"], keys.announce("r7"))
    try:
        sessions["dashboard"].put(keys.announce("r7"), b"dashboard-fake")
        arrived = put_until_received(sessions["edge"], keys.announce("r7"), b"edge-real", got)
        time.sleep(SETTLE_S)
        assert b"dashboard-fake" not in arrived + drain(got)
    finally:
        sub.undeclare()


def test_edge_liveliness_is_visible_to_offboard_and_operator_only(sessions):
    token = sessions["edge"].liveliness().declare_token(keys.edge_alive("r8"))

    def alive(role):
        return [str(r.ok.key_expr) for r in sessions[role].liveliness().get(keys.ANY_EDGE_ALIVE, timeout=0.5)
                if r.ok is not None]
    try:
        assert wait_until(lambda: keys.edge_alive("r8") in alive("offboard"))
        assert wait_until(lambda: keys.edge_alive("r8") in alive("operator"))
        assert alive("dashboard") == []
    finally:
        token.undeclare()


# ---- the process -----------------------------------------------------------------

def test_router_stops_cleanly_on_sigterm():
    proc = start_router()
    code, err = stop_router(proc)
    assert code == 0, err
    assert b"STOPPING=1" in proc.messages
    assert "router closed" in err


def test_second_router_on_a_busy_port_fails_with_one_line(router):
    result = subprocess.run(
        [sys.executable, "-m", "hallnav.cli", "router", "--config", str(ZENOH_DIR / "router.json5"),
         "--listen", router.endpoint],
        capture_output=True, text=True, timeout=20, env={"RUST_LOG": "off", "PATH": "/usr/bin:/bin"},
    )
    assert result.returncode == 1
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("hallnav router: cannot start the router (tcp/127.0.0.1:")
    assert "Address already in use" in last


@pytest.mark.parametrize("sender,key,reader,profile", [
    ("edge", keys.prediction("r6"), "offboard", "latest"),
    ("edge", keys.status("r6"), "operator", "reliable"),
    ("edge", keys.event("r6"), "offboard", "event"),
    ("offboard", keys.telemetry("r6", "mission"), "dashboard", "json"),
    ("edge", keys.announce("r6"), "dashboard", "json"),
    ("edge", keys.guide("r6"), "operator", "latest"),
])
def test_declared_publishers_reach_their_readers(sessions, sender, key, reader, profile):
    """The services publish through declared publishers, which send only to subscribers they
    have heard of: the router must pass subscriber declarations on to the publisher's side."""
    from hallnav.shared.session import declare_publisher

    sub, got = collect(sessions[reader], key)
    publisher = declare_publisher(sessions[sender], key, profile)
    try:
        deadline = time.monotonic() + 5.0
        seen: list[bytes] = []
        while time.monotonic() < deadline and b"hello" not in seen:
            publisher.put(b"hello")
            time.sleep(0.1)
            seen += drain(got)
        assert b"hello" in seen, f"{sender}'s declared publisher on {key} never reached {reader}"
    finally:
        publisher.undeclare()
        sub.undeclare()


def test_large_payloads_reach_the_offboard_as_bytes_not_in_a_senders_shared_memory(sessions):
    """offboard.json5 turns shared memory off: a payload from a sender on the same host arrives as
    plain bytes, so no sender's 16 MiB pool is mapped into (and counted in the memory of) the service.
    The operator, on zenoh's default, shows that the sender did use shared memory for it."""
    key, body = keys.status("r9"), bytes(range(256)) * 4096   # 1 MiB: far past zenoh's 3 KB threshold
    got: dict[str, queue.Queue] = {"offboard": queue.Queue(), "operator": queue.Queue()}
    subs = [sessions[role].declare_subscriber(
        key, lambda s, q=q: q.put((s.payload.as_shm() is not None, payload_bytes(s)))) for role, q in got.items()]
    seen: dict[str, list[tuple[bool, bytes]]] = {role: [] for role in got}
    try:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not any(shm for shm, _ in seen["operator"]):
            sessions["edge"].put(key, body)
            time.sleep(0.1)
            for role, q in got.items():
                seen[role] += drain(q)
        time.sleep(SETTLE_S)
        for role, q in got.items():
            seen[role] += drain(q)
    finally:
        for sub in subs:
            sub.undeclare()
    if not any(shm for shm, _ in seen["operator"]):
        pytest.skip("zenoh used no shared memory on this host: nothing to keep out")
    assert seen["offboard"] and all(data == body for _, data in seen["offboard"])
    assert not any(shm for shm, _ in seen["offboard"])
